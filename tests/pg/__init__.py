"""A real PostgreSQL server for the storage tests (Debian's `postgresql`, see `make postgres`)."""
