"""Faults the worker survives, each measured: the tick the current reaches zero (counted
from the tick the fault hits, on the loop's fake clock: 0 = that very tick) and the samples
of the run that are lost, through to the database.

Each case drives a run (or an identification experiment) with current flowing, injects
the fault, and stores the run with the app's own `RunPersister` into SQLite; the database
is then reopened and checked. On the simulator and on the emulated DAS-1600 (where the
card's D/A codes are read back after the faulting tick). The figures are written to
test-output/fault-figures-worker.json for the README.
"""

import errno
import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, STEP, Loop

from backend.app.persister import RunPersister, TrackedRun
from backend.control.pd import PD, PDGains
from backend.identification.plans import SquareWavePlan
from backend.storage.database import create_db_engine
from backend.storage.migrate import upgrade_to_head
from backend.storage.models import RunCreate
from backend.storage.recorder import RunRecorder as StoredRun
from backend.storage.signals import decode_chunk
from backend.worker import EStop, SelectController, StartExperiment, StartRun
from backend.worker.commands import ControllerChange
from backend.worker.ring import FIELD
from hardware.daq.das1600 import DAC_LOW

FAULT_TICK = 60
"""The run starts at tick 0; the fault hits at this tick."""
FIGURES: dict[str, dict] = {}


class LoopAsWorker:
    """What the persister reads of the worker (its runs, its ring, its period), over the
    in-process loop: the boundary, not a mock of it."""

    def __init__(self, loop: Loop) -> None:
        self.loop = loop
        self.config = loop.config

    def run(self, run_id):
        return self.loop.recorder.runs.get(run_id)

    def read_samples(self, since):
        return self.loop.ring.read_since(since)

    def hold(self, reader, index):
        """The in-process loop ticks only when told to: it never writes over a reader."""

    def release(self, reader):
        """As `hold`: nothing held."""


class RaisesAt(PD):
    """PD that raises at its `at`-th step (a bug in a controller, mid-run)."""

    name = "pd"

    def __init__(self, at: int) -> None:
        super().__init__(PDGains(2.9, 1.4))
        self.at = at
        self.steps = 0

    def step(self, sample):
        self.steps += 1
        if self.steps == self.at:
            raise ZeroDivisionError("a bug in the controller")
        return super().step(sample)


def read_accesses(card, loop) -> int:
    """Port accesses of one tick's read (those before the first D/A write)."""
    card.port_log = []
    loop.run(1)
    log, card.port_log = card.port_log, None
    dac0 = card.base_address + DAC_LOW[0]
    return next(i for i, (kind, port, _) in enumerate(log) if kind == "out" and port == dac0)


def inject(fault, loop):
    """Arm `fault` so that it hits the next tick; the commands to send before it. A port
    error is one failed access (the card answers again, so the driver can zero it; a card
    that never answers again cannot be zeroed by software, and the driver says so). The
    simulator has the card's fault model, one access per read, write and zeroing."""
    emulated = loop.config.backend == "das1600-emulated"
    faulty = loop.daq.rig.card if emulated else loop.daq
    if fault == "daq read error":
        faulty.fail_io(count=1, error=errno.EIO)
    elif fault == "daq write error":
        before = read_accesses(faulty, loop) if emulated else 1
        faulty.fail_io(after_accesses=before, count=1, error=errno.EIO)
    elif fault == "conversion stalls":
        faulty.stall_conversions = True
    elif fault in ("e-stop in a run", "e-stop in an identification"):
        return [EStop(f"operator: {fault}")]
    return []


def start(fault, loop):
    if fault == "controller exception":
        loop.send(SelectController("pd", PD_GAINS))
        change = ControllerChange(RaisesAt(FAULT_TICK + 1), "pd", dict(PD_GAINS), retune=False)
        loop.core.submit(change)
        return [StartRun(1, STEP)]
    if fault == "e-stop in an identification":
        return [StartExperiment(1, SquareWavePlan(amplitude_deg=60.0, period_s=1.0))]
    return [SelectController("pd", PD_GAINS), StartRun(1, STEP)]


FAULTS = [
    "daq read error",
    "daq write error",
    "conversion stalls",
    "controller exception",
    "e-stop in a run",
    "e-stop in an identification",
]
CASES = [(fault, backend) for fault in FAULTS for backend in ("sim", "das1600-emulated")]


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('faults') / 'flexlab.db'}"
    upgrade_to_head(url)
    engine = create_db_engine(url)
    yield url, engine
    engine.dispose()
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "fault-figures-worker.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


@pytest.mark.parametrize(("fault", "backend"), CASES, ids=[f"{f}-{b}" for f, b in CASES])
def test_a_fault_zeroes_the_current_within_one_tick_and_the_run_is_stored_aborted(
    database, fault, backend
):
    url, engine = database
    loop = Loop(backend)
    worker = LoopAsWorker(loop)
    persister = RunPersister(worker)
    stored = StoredRun(engine, RunCreate(label=fault, backend=backend, controller_type="pd"))
    persister.track(TrackedRun(stored.run_id, 1, stored, loop.ring.write_index, fault, None))
    try:
        loop.run(FAULT_TICK, at={0: start(fault, loop)})
        persister.step()  # part of the run is in the database before the fault
        commands = inject(fault, loop)
        fault_tick = loop.core.tick
        before = loop.ring.read_since(fault_tick - 1).data
        assert abs(before[0, FIELD["effort"]]) > 0.05, "current flows before the fault"
        samples = loop.run(3, at={fault_tick: commands})
        effort = samples[:, FIELD["effort"]]
        ticks_to_zero = int(np.argmax(effort == 0.0))
        assert effort[ticks_to_zero] == 0.0 and np.all(effort[ticks_to_zero:] == 0.0)
        if backend == "das1600-emulated":
            assert loop.daq.rig.card.dac_codes == [0, 0]
        assert loop.core.estopped
        loop.collect()
        record = loop.recorder.runs[1]
        assert record.status == "aborted" and record.lost == 0
        persister.step()
        assert persister.tracked(stored.run_id) is None  # closed in the database
    finally:
        loop.close()

    # The database afterwards, opened as a new connection: the run, its signals, integrity.
    path = url.removeprefix("sqlite:///")
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        status, reason = db.execute(
            "SELECT status, reason FROM run WHERE id = ?", (stored.run_id,)
        ).fetchone()
        chunks = db.execute(
            "SELECT data FROM run_signal_chunk WHERE run_id = ? AND channel = 'effort'"
            " ORDER BY seq",
            (stored.run_id,),
        ).fetchall()
    stored_effort = np.concatenate([decode_chunk(data) for (data,) in chunks])
    ticks_run = record.last_tick - record.first_tick + 1
    assert status.lower() == "aborted" and reason == record.reason
    assert len(stored_effort) == len(record.samples) == ticks_run
    np.testing.assert_allclose(stored_effort, record.signal("effort"), rtol=1e-6)
    FIGURES[f"{fault} ({backend})"] = {
        "ticks_to_zero_current": ticks_to_zero,
        "time_to_zero_current_ms": round((ticks_to_zero + 1) * loop.config.period_s * 1e3, 1),
        "samples_lost": ticks_run - len(stored_effort),
        "samples_stored": len(stored_effort),
        "reason": record.reason,
    }
    assert ticks_to_zero == 0 and math.isfinite(stored_effort[-1])
