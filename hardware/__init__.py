"""The DAQ boundary and the plant simulator. Imports nothing from `backend`."""
