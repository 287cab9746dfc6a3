"""Engines from URLs: SQLite pragmas, clear errors for bad URLs; presets' unique names."""

import pytest
from pg.server import free_port
from sqlalchemy import text
from sqlmodel import Session, select

from backend.storage.database import (
    DATABASE_URL_ENV,
    DEFAULT_DATABASE_URL,
    create_db_engine,
    database_url_from_env,
)
from backend.storage.errors import DatabaseUnavailable, PresetNameTaken
from backend.storage.models import ControllerPreset, PresetCreate
from backend.storage.presets import create_preset


def test_sqlite_file_and_folder_created_in_wal_mode_with_foreign_keys(tmp_path):
    path = tmp_path / "new" / "folder" / "flexlab.db"
    engine = create_db_engine(f"sqlite:///{path}")
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()
    assert path.exists()


def test_url_from_environment_or_default(monkeypatch):
    monkeypatch.delenv(DATABASE_URL_ENV, raising=False)
    assert database_url_from_env() == DEFAULT_DATABASE_URL == "sqlite:///./data/flexlab.db"
    monkeypatch.setenv(DATABASE_URL_ENV, "postgresql://lab@db/flexlab")
    assert database_url_from_env() == "postgresql://lab@db/flexlab"


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("not a database url", "'not a database url'"),
        ("postgresql://lab:s3cret@host:notaport/db", "'postgresql://lab:***@host:notaport/db'"),
        ("nosuchdb://lab:s3cret@host/db", "nosuchdb://lab:***@host/db"),
    ],
)
def test_malformed_or_unknown_url_is_one_clear_error(url, shown):
    with pytest.raises(DatabaseUnavailable, match="database") as error:
        create_db_engine(url)
    assert shown in str(error.value)
    assert "s3cret" not in str(error.value)


def test_unreachable_postgres_names_the_url_without_password():
    port = free_port()  # nothing listens there
    with pytest.raises(DatabaseUnavailable) as error:
        create_db_engine(f"postgresql://lab:s3cret@127.0.0.1:{port}/flexlab")
    message = str(error.value)
    assert message.startswith(
        f"cannot connect to database postgresql+psycopg://lab:***@127.0.0.1:{port}/flexlab: "
    )
    assert "s3cret" not in message


def test_missing_postgres_database_is_a_clear_error(postgres_server):
    with pytest.raises(DatabaseUnavailable, match='database "no_such_db" does not exist'):
        create_db_engine(postgres_server.url("no_such_db"))


def test_sqlite_file_that_cannot_be_created_is_a_clear_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(DatabaseUnavailable, match=f"cannot use database sqlite:///{blocker}/x.db"):
        create_db_engine(f"sqlite:///{blocker}/x.db")


def test_preset_names_are_unique_with_a_clear_error(db_engine):
    pd = PresetCreate(name="thesis PD", controller_type="pd", gains={"kp": 1.3, "kd": 0.62})
    with Session(db_engine) as session:
        stored = create_preset(session, pd)
        assert stored.id is not None
        duplicate = pd.model_copy(update={"gains": {"kp": 2.9, "kd": 1.4}})
        with pytest.raises(PresetNameTaken, match="a controller preset named 'thesis PD' already"):
            create_preset(session, duplicate)
        create_preset(session, PresetCreate(name="optimised PD", controller_type="pd"))
    with Session(db_engine) as session:
        presets = session.exec(select(ControllerPreset).order_by(ControllerPreset.name)).all()
        assert [(p.name, p.gains) for p in presets] == [
            ("optimised PD", {}),
            ("thesis PD", {"kp": 1.3, "kd": 0.62}),
        ]
