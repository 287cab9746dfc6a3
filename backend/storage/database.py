"""Engine from a database URL: SQLite (WAL, foreign keys) or PostgreSQL (psycopg 3)."""

import os
import re
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.engine import URL, Engine, make_url

from backend.storage.errors import DatabaseUnavailable

DATABASE_URL_ENV = "FLEXLAB_DATABASE_URL"
DATABASE_FILE = "flexlab.db"
DEFAULT_DATABASE_URL = f"sqlite:///./data/{DATABASE_FILE}"
POSTGRES_CONNECT_TIMEOUT_S = 10


def database_url_from_env() -> str:
    """`FLEXLAB_DATABASE_URL`, or the SQLite file ./data/flexlab.db."""
    return os.environ.get(DATABASE_URL_ENV) or DEFAULT_DATABASE_URL


def redact_url(url: str | URL) -> str:
    """The URL with its password replaced by ***, even when it does not parse."""
    if isinstance(url, URL):
        return url.render_as_string(hide_password=True)
    return re.sub(r"(//[^:/@]*:)[^@/]*@", r"\1***@", url)


def parse_database_url(url: str | URL) -> URL:
    """Parse, defaulting PostgreSQL to the psycopg 3 driver."""
    try:
        parsed = make_url(url)
    except (sa.exc.ArgumentError, ValueError):
        raise DatabaseUnavailable(
            f"invalid database URL {redact_url(url)!r}: expected e.g. "
            "sqlite:///./data/flexlab.db or postgresql://user:password@host/dbname"
        ) from None
    if parsed.drivername in ("postgresql", "postgres"):
        parsed = parsed.set(drivername="postgresql+psycopg")
    return parsed


def _on_sqlite_connect(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()


def create_db_engine(url: str | URL | None = None) -> Engine:
    """An engine for `url` (default: from the environment), checked by one connection.

    SQLite: the file's folder is created if missing; every connection uses WAL and
    enforces foreign keys. PostgreSQL: psycopg 3, connection timeout 10 s.
    Raises DatabaseUnavailable naming the URL (password hidden) and the cause.
    """
    parsed = parse_database_url(url or database_url_from_env())
    shown = redact_url(parsed)
    connect_args = {}
    try:
        if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        if parsed.get_backend_name() == "postgresql" and "connect_timeout" not in parsed.query:
            connect_args["connect_timeout"] = POSTGRES_CONNECT_TIMEOUT_S
        engine = sa.create_engine(parsed, connect_args=connect_args, pool_pre_ping=True)
    except (sa.exc.ArgumentError, sa.exc.NoSuchModuleError, ImportError, OSError) as exc:
        raise DatabaseUnavailable(f"cannot use database {shown}: {exc}") from exc
    if engine.dialect.name == "sqlite":
        sa.event.listen(engine, "connect", _on_sqlite_connect)
    try:
        with engine.connect():
            pass
    except sa.exc.DBAPIError as exc:
        engine.dispose()
        cause = " ".join(str(exc.orig).split()) or type(exc.orig).__name__
        raise DatabaseUnavailable(f"cannot connect to database {shown}: {cause}") from exc
    return engine
