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
    "commissioning",
}

RUN = (
    "INSERT INTO run (label, tags, backend, controller_type, gains, reference, home_first,"
    " forced, status, started_at) VALUES ('r', '[]', 'sim', 'pd', '{}', '{}', false,"
    " false, 'completed', '2026-12-21 16:00:00+00:00')"
)
"""A run as the schema of 0003 to 0005 stores it."""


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


def identification_columns(url: str) -> set[str]:
    engine = create_db_engine(url)
    try:
        return {c["name"] for c in sa.inspect(engine).get_columns("identification")}
    finally:
        engine.dispose()


def test_0004_adds_the_verdict_and_its_downgrade_fails_the_rejected(database_url):
    """0004 adds rejection_reasons and accepted_at to a database holding
    identifications; its downgrade drops them and makes a rejected row failed, with the
    reason (the older schema knows no `rejected`)."""
    config = alembic_config(database_url)
    command.upgrade(config, "0003")
    engine = create_db_engine(database_url)
    row = (
        "INSERT INTO identification (kind, payload_label, config, status, progress, created_at)"
        " VALUES ('multisine', '0 g', '{}', :status, 1.0, '2026-12-15 20:00:00+00:00')"
    )
    try:
        with engine.begin() as connection:
            connection.execute(sa.text(row), {"status": "completed"})
        assert not {"rejection_reasons", "accepted_at"} & identification_columns(database_url)
        command.upgrade(config, "0004")
        assert {"rejection_reasons", "accepted_at"} <= identification_columns(database_url)
        with engine.begin() as connection:
            connection.execute(sa.text(row), {"status": "rejected"})
            connection.execute(
                sa.text(
                    "UPDATE identification SET rejection_reasons = :reasons"
                    " WHERE status = 'rejected'"
                ),
                {"reasons": '["base strain G_2: the fit is 12.0 %"]'},
            )
        command.downgrade(config, "0003")
        assert not {"rejection_reasons", "accepted_at"} & identification_columns(database_url)
        with engine.connect() as connection:
            rows = connection.execute(
                sa.text("SELECT status, error FROM identification ORDER BY id")
            ).all()
        assert [tuple(r) for r in rows] == [
            ("completed", None),
            ("failed", "rejected by the quality gate"),
        ]
    finally:
        engine.dispose()


def test_0005_holds_the_twins_channels_and_its_downgrade_drops_them(database_url):
    """0005 adds the commissioning table and run.twin, and widens a signal
    channel's name to 40 characters (`predicted_second_strain`); its downgrade deletes the
    chunks whose channel the older schema cannot hold and keeps the rest."""
    config = alembic_config(database_url)
    command.upgrade(config, "0005")
    engine = create_db_engine(database_url)
    chunk = "INSERT INTO run_signal_chunk (run_id, channel, seq, data) VALUES (1, :channel, 0, '')"
    try:
        with engine.begin() as connection:
            connection.execute(sa.text(RUN))
            for channel in ("angle", "predicted_second_strain"):
                connection.execute(sa.text(chunk), {"channel": channel})
        command.downgrade(config, "0004")
        assert "commissioning" not in table_names(database_url)
        with engine.connect() as connection:
            channels = connection.execute(sa.text("SELECT channel FROM run_signal_chunk")).all()
        assert [c for (c,) in channels] == ["angle"]
    finally:
        engine.dispose()


def test_0006_stores_the_plant_model_of_a_run_and_older_runs_read_null(database_url):
    """0006 adds run.plant_model: a run stored before it reads null; its downgrade drops it
    and keeps the run."""
    config = alembic_config(database_url)
    command.upgrade(config, "0005")
    engine = create_db_engine(database_url)
    try:
        with engine.begin() as connection:
            connection.execute(sa.text(RUN))
        command.upgrade(config, "0006")
        with engine.begin() as connection:
            assert connection.execute(sa.text("SELECT plant_model FROM run")).all() == [(None,)]
            connection.execute(sa.text("UPDATE run SET plant_model = 'thesis:380'"))
        command.downgrade(config, "0005")
        columns = {c["name"] for c in sa.inspect(engine).get_columns("run")}
        assert "plant_model" not in columns
        with engine.connect() as connection:
            assert connection.execute(sa.text("SELECT label FROM run")).all() == [("r",)]
    finally:
        engine.dispose()
