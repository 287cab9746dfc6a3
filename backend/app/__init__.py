"""The web application: FastAPI app, settings, operator access, the lab service over the
hardware worker and storage, the live WebSocket fan-out, REST routes (see API.md)."""
