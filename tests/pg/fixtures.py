"""Pytest fixtures: one PostgreSQL server per test session, a fresh database per test,
and `database_url` parametrised over SQLite and PostgreSQL."""

import itertools
from collections.abc import Iterator

import pytest
from sqlalchemy.engine import Engine

from backend.storage.database import create_db_engine
from backend.storage.migrate import upgrade_to_head
from pg.server import PostgresServer

_database_numbers = itertools.count()


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    server = PostgresServer()
    server.start()
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path) -> str:
    """The URL of an empty database: a SQLite file, or a new database on the test server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'data' / 'flexlab.db'}"
    server = request.getfixturevalue("postgres_server")
    return server.create_database(f"flexlab_test_{next(_database_numbers)}")


@pytest.fixture
def db_engine(database_url: str) -> Iterator[Engine]:
    """An engine on a database migrated to head."""
    upgrade_to_head(database_url)
    engine = create_db_engine(database_url)
    yield engine
    engine.dispose()
