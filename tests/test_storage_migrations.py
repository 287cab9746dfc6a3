"""Migrations on an empty database of each backend: upgrade to head, no drift, downgrade."""

import os
import subprocess
import sys
from pathlib import Path

import sqlalchemy as sa
from alembic import command

from backend.storage.database import DATABASE_URL_ENV, create_db_engine
from backend.storage.migrate import alembic_config, upgrade_to_head

REPO = Path(__file__).resolve().parents[1]
TABLES = {
    "alembic_version",
    "run",
    "run_gain_change",
    "run_signal_chunk",
    "controller_preset",
    "identification",
}


def table_names(url: str) -> set[str]:
    engine = create_db_engine(url)
    try:
        return set(sa.inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_upgrade_head_then_alembic_check_finds_no_drift(database_url):
    upgrade_to_head(database_url)
    assert table_names(database_url) == TABLES
    alembic = Path(sys.executable).with_name("alembic")
    check = subprocess.run(
        [str(alembic), "check"],
        cwd=REPO,
        env={**os.environ, DATABASE_URL_ENV: database_url},
        capture_output=True,
        text=True,
        check=False,
    )
    assert check.returncode == 0, check.stderr
    assert "No new upgrade operations detected" in check.stdout


def test_downgrade_to_base_removes_every_table(database_url):
    upgrade_to_head(database_url)
    command.downgrade(alembic_config(database_url), "base")
    assert table_names(database_url) == {"alembic_version"}
