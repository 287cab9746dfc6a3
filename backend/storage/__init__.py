"""Storage: runs, their signals and controller presets in SQLite or PostgreSQL.

Modules: `models` (SQLModel tables and API families), `database` (engine from a URL),
`migrate` (Alembic upgrade), `recorder` (writing a run as it goes, reading it back),
`presets` (named gain sets).
"""
