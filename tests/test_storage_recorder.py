"""The run recorder on SQLite and PostgreSQL: signals round-trip at float32 precision,
a killed recorder loses only what it had not flushed, restarts mark running runs aborted."""

import signal
import subprocess
import sys
import textwrap
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlmodel import Session, select

from backend.simulation.metrics import Metrics
from backend.simulation.runner import COLUMNS
from backend.storage.errors import RunNotFound
from backend.storage.models import (
    LoopTiming,
    Run,
    RunCreate,
    RunPublic,
    RunSignalChunk,
    RunStatus,
)
from backend.storage.recorder import RunRecorder
from backend.storage.runs import (
    RESTART_REASON,
    delete_run,
    list_runs,
    mark_unfinished_runs_aborted,
)
from backend.storage.signals import read_signals

PD_RUN = RunCreate(
    label="step 100 deg",
    tags=["pd", "thesis"],
    backend="sim",
    payload_g=0,
    controller_type="pd",
    gains={"kp": 1.3, "kd": 0.62},
    reference={"type": "step", "amplitude_deg": 100.0},
)


class FakeClock:
    """Monotonic seconds that pass only when a test says so."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def random_signals(n: int, t0: float = 0.0, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    signals = {column: rng.normal(scale=3.0, size=n) for column in COLUMNS}
    signals["t"] = t0 + np.arange(n) * 0.003
    return signals


def test_signals_round_trip_at_float32_precision_with_t_from_the_first_sample(db_engine):
    clock = FakeClock()
    recorder = RunRecorder(db_engine, PD_RUN, clock=clock)
    loop_t0 = 86400.0  # a worker that has run for a day: float32 would resolve 8 ms
    expected = random_signals(2000, t0=loop_t0)
    for start in range(0, 2000, 50):  # 50-sample batches 0.15 s apart: every 7th flushes
        batch = {column: values[start : start + 50] for column, values in expected.items()}
        recorder.append(batch if start % 100 else np.column_stack(list(batch.values())))
        clock.now += 0.15
    recorder.finish(RunStatus.completed)
    expected["t"] -= loop_t0

    with Session(db_engine) as session:
        signals = read_signals(session, recorder.run_id)
        chunks = session.exec(
            select(RunSignalChunk).where(RunSignalChunk.run_id == recorder.run_id)
        ).all()
    assert list(signals) == list(COLUMNS)
    for column in COLUMNS:
        assert signals[column].dtype == np.float32
        np.testing.assert_array_equal(signals[column], expected[column].astype(np.float32))
        np.testing.assert_allclose(signals[column], expected[column], rtol=2**-24, atol=0)
    np.testing.assert_allclose(np.diff(signals["t"]), 0.003, atol=1e-6)
    seqs = {chunk.seq for chunk in chunks}
    assert len(seqs) == 6 and len(chunks) == 6 * len(COLUMNS)  # 5 timed flushes + finish


def test_run_metadata_gain_changes_metrics_and_timing_read_back(db_engine):
    clock = FakeClock()
    recorder = RunRecorder(db_engine, PD_RUN, clock=clock)
    recorder.record_gain_change(300, "pid", {"kp": 2.9, "ki": 0.1, "kd": 1.4})
    recorder.record_gain_change(100, "pd", {"kp": 2.0, "kd": 1.0})
    recorder.append(random_signals(10))
    metrics = Metrics(0.51, 0.12, float("inf"), 1.5, 2.4, 0.8, 0.3, 2.2)
    timing = {  # as the worker's timing_summary gives it, with figures beyond LoopTiming's
        "ticks": 10,
        "lateness_p50_ms": 0.14,
        "lateness_p99_ms": 0.26,
        "lateness_max_ms": 0.9,
        "overruns": 0,
        "late_ticks": 0,
    }
    recorder.finish("stopped", reason="stopped by operator", metrics=metrics, timing=timing)

    with Session(db_engine) as session:
        run = RunPublic.model_validate(session.get(Run, recorder.run_id))
    # Read as it ran: no shaper is the shaper "none"; a stopped run has no settling time.
    created = PD_RUN.model_dump()
    assert run.model_dump(include=set(RunCreate.model_fields)) == {
        **created,
        "gains": {**created["gains"], "shaper": "none"},
    }
    assert (run.status, run.reason) == (RunStatus.stopped, "stopped by operator")
    assert [change.model_dump() for change in run.gain_changes] == [
        {"tick": 100, "controller_type": "pd", "gains": {"kp": 2.0, "kd": 1.0, "shaper": "none"}},
        {
            "tick": 300,
            "controller_type": "pid",
            "gains": {"kp": 2.9, "ki": 0.1, "kd": 1.4, "shaper": "none"},
        },
    ]
    assert run.metrics == {**metrics.as_dict(), "second_strain_settling_time_s": None}
    assert run.verdict == "missed" and run.findings[0] == "stopped: stopped by operator"
    assert run.timing == LoopTiming(**timing) and run.timing.model_dump() == timing
    assert run.started_at.tzinfo == UTC and run.ended_at >= run.started_at
    with pytest.raises(RuntimeError, match="is finished"):
        recorder.append(random_signals(1))


def test_bad_sample_batches_are_refused_naming_the_problem(db_engine):
    recorder = RunRecorder(db_engine, PD_RUN, clock=FakeClock())
    signals = random_signals(5)
    with pytest.raises(ValueError, match="exactly the channels t, reference"):
        recorder.append({k: v for k, v in signals.items() if k != "effort"})
    with pytest.raises(ValueError, match="one length"):
        recorder.append({**signals, "effort": signals["effort"][:3]})
    with pytest.raises(ValueError, match=r"shape \(T, 7\), not \(5, 6\)"):
        recorder.append(np.zeros((5, 6)))
    with pytest.raises(ValueError, match="not running"):
        recorder.finish(RunStatus.running)


CRASHING_RECORDER = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from backend.storage.database import create_db_engine
    from backend.storage.models import RunCreate
    from backend.storage.recorder import RunRecorder

    now = [0.0]
    db_engine = create_db_engine(sys.argv[1])
    run = RunCreate(backend="sim", controller_type="pd", gains={"kp": 1.3, "kd": 0.62})
    recorder = RunRecorder(db_engine, run, clock=lambda: now[0])
    print(recorder.run_id, flush=True)
    recorder.record_gain_change(10, "pd", {"kp": 2.0})
    recorder.append(np.full((333, 7), 1.0))
    now[0] = 1.0
    recorder.append(np.full((1, 7), 2.0))     # a second has passed: 334 samples flushed
    recorder.record_gain_change(400, "pd", {"kp": 3.0})
    recorder.append(np.full((200, 7), 3.0))   # not flushed when the process dies
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_killed_recorder_loses_only_the_unflushed_part(db_engine, database_url):
    child = subprocess.run(
        [sys.executable, "-c", CRASHING_RECORDER, database_url],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    run_id = int(child.stdout)

    with Session(db_engine) as session:  # another process and connection
        signals = read_signals(session, run_id)
        run = session.get(Run, run_id)
        assert run.status == RunStatus.running
        assert [(change.tick, change.gains) for change in run.gain_changes] == [(10, {"kp": 2.0})]
    expected = np.r_[np.full(333, 1.0), 2.0].astype(np.float32)
    for column in COLUMNS:
        t_offset = 1.0 if column == "t" else 0.0  # t is stored from the first sample
        np.testing.assert_array_equal(signals[column], expected - t_offset)
    if db_engine.dialect.name == "sqlite":
        with db_engine.connect() as connection:
            assert connection.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"

    assert mark_unfinished_runs_aborted(db_engine) == [run_id]
    with Session(db_engine) as session:
        run = session.get(Run, run_id)
        assert (run.status, run.reason, run.ended_at) == (RunStatus.aborted, RESTART_REASON, None)


def test_restart_marks_only_running_runs_aborted(db_engine):
    finished = RunRecorder(db_engine, PD_RUN, clock=FakeClock())
    finished.finish(RunStatus.completed)
    unfinished = [RunRecorder(db_engine, PD_RUN, clock=FakeClock()).run_id for _ in range(2)]

    assert mark_unfinished_runs_aborted(db_engine, reason="interrupted: test") == unfinished
    assert mark_unfinished_runs_aborted(db_engine) == []
    with Session(db_engine) as session:
        statuses = {run.id: (run.status, run.reason) for run in session.exec(select(Run))}
    assert statuses == {
        finished.run_id: (RunStatus.completed, None),
        **{run_id: (RunStatus.aborted, "interrupted: test") for run_id in unfinished},
    }


def test_deleting_a_run_deletes_its_signals_and_gain_changes(db_engine):
    recorder = RunRecorder(db_engine, PD_RUN, clock=FakeClock())
    recorder.record_gain_change(5, "pd", {"kp": 2.0})
    recorder.append(random_signals(20))
    recorder.finish(RunStatus.completed)
    with Session(db_engine) as session:
        assert delete_run(session, recorder.run_id)
        assert not delete_run(session, recorder.run_id)
        assert session.exec(select(RunSignalChunk)).all() == []
        with pytest.raises(RunNotFound, match=f"no run with id {recorder.run_id}"):
            read_signals(session, recorder.run_id)


def test_list_runs_filters_by_label_tag_controller_status_newest_first(db_engine):
    runs = [
        ("PD step", ["a", "b"], "pd"),
        ("pd sine 100%", ["ab"], "pd"),
        ("LQR step", [], "lqr"),
        ("lqr_x", ['q"a"'], "lqr"),
    ]
    start = datetime(2026, 1, 1, tzinfo=UTC)
    with Session(db_engine) as session:
        for minute, (label, tags, controller) in enumerate(runs):
            session.add(
                Run(
                    **PD_RUN.model_dump(exclude={"label", "tags", "controller_type"}),
                    label=label,
                    tags=tags,
                    controller_type=controller,
                    started_at=start + timedelta(minutes=minute),
                    status=RunStatus.completed if minute % 2 else RunStatus.running,
                )
            )
        session.commit()

        def labels(**filters) -> tuple[list[str], int]:
            page, total = list_runs(session, **filters)
            return [run.label for run in page], total

        assert labels() == (["lqr_x", "LQR step", "pd sine 100%", "PD step"], 4)
        assert labels(label="pd") == (["pd sine 100%", "PD step"], 2)
        assert labels(label="0%") == (["pd sine 100%"], 1)
        assert labels(label="r_") == (["lqr_x"], 1)
        assert labels(tag="a") == (["PD step"], 1)
        assert labels(tag="ab") == (["pd sine 100%"], 1)
        assert labels(tag='q"a"') == (["lqr_x"], 1)
        assert labels(tag="c") == ([], 0)
        assert labels(controller_type="lqr", status=RunStatus.completed) == (["lqr_x"], 1)
        assert labels(limit=2, offset=1) == (["LQR step", "pd sine 100%"], 4)
