"""Faults the worker or the backend does not survive, and a full disk, on real processes:
the worker SIGKILLed (the backend zeroes the card itself), the backend SIGKILLed (the
worker zeroes and exits), the database's disk full while recording (a real 4 MiB tmpfs:
the run is E-stopped, not left moving unrecorded). Each ends with the database reopened
cleanly and a restart that marks the unfinished run aborted and starts a clean worker.

Wall-clock figures (time to zero current, data lost) are measured with the monotonic
clock and written to test-output/fault-figures-process.json; the asserted bounds are
generous for a loaded 2-core machine — bench figures are in the report.
"""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from test_access import AUTH, TOKEN, free_port, served_app
from test_config_errors import CODE_UNDER_TEST, processes_with
from test_worker_process import ZEROED_WITHIN_MS, zeroed_report

from backend.simulation.reference import Reference
from backend.worker import HardwareWorker, SelectController, WorkerConfig
from backend.worker.ring import FLAG_ESTOP
from hardware.daq import DaqConfig, EmulatedDas1600, EmulatedDas1600Daq, EmulatedRig
from hardware.daq.sim import SimDaq, build_plant

FLEXLAB = str(Path(sys.executable).with_name("flexlab"))
PERIOD_S = 0.003
LONG_RUN = {
    "controller": {"type": "pd", "kp": 2.9, "kd": 1.4},
    "reference": {"type": "sine", "amplitude_deg": 30.0, "period_s": 2.0},
    "duration_s": 120.0,
    "label": "fault",
}
FIGURES: dict[str, dict] = {}


@pytest.fixture(scope="module", autouse=True)
def figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "fault-figures-process.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


def wait_for(predicate, timeout_s=30.0, what="condition", every_s=0.02):
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(every_s)
    return value


def stored_samples(client, run_id) -> int:
    return len(client.get(f"/api/runs/{run_id}/signals").json()["t"])


def integrity(db_path) -> str:
    with sqlite3.connect(db_path) as db:
        return db.execute("PRAGMA integrity_check").fetchone()[0]


def start_long_run(client) -> tuple[int, float]:
    """A run with current flowing; (its id, monotonic time it started)."""
    response = client.post("/api/runs", json=LONG_RUN, headers=AUTH)
    assert response.status_code == 201, response.text
    return response.json()["id"], time.monotonic()


# -- worker killed -----------------------------------------------------------------------------


def held_outputs(backend):
    """The backend's own path to the outputs, holding what they held when the worker died
    mid-run: (safe_daq for HardwareWorker, predicate "the outputs are zero now")."""
    daq_config = DaqConfig()
    if backend == "sim":
        daq = SimDaq(daq_config, build_plant(daq_config.sim, daq_config.calibration))
        daq.commanded_current_a = 1.5
        return (lambda: daq), lambda: daq.commanded_current_a == 0.0 and not daq.is_open
    card = EmulatedDas1600(dac_range_v=daq_config.das1600.dac_range_v)
    card.dac_codes = [3000, 4095]

    def safe_daq():
        rig = EmulatedRig(card, build_plant(daq_config.sim, daq_config.calibration), daq_config)
        return EmulatedDas1600Daq(daq_config, rig)

    return safe_daq, lambda: card.dac_codes == [0, 0]


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_worker_killed_the_backend_zeroes_the_outputs(backend):
    """The backend's own path to the outputs (the same DAQ / card object the test reads)."""
    safe_daq, zero = held_outputs(backend)
    config = WorkerConfig(backend=backend, realtime=False, watchdog_s=10.0)
    worker = HardwareWorker(config, safe_daq=safe_daq)
    worker.start()
    try:
        worker.command(SelectController("pd", {"kp": 2.9, "kd": 1.4}))
        run_id = worker.start_run(Reference("step", 30.0))
        wait_for(lambda: worker.run(run_id) is not None, what="the run")
        assert not zero()
        killed = time.monotonic()
        os.kill(worker.pid, signal.SIGKILL)
        wait_for(zero, timeout_s=10.0, what="zero", every_s=0.0005)
        zeroed_ms = (time.monotonic() - killed) * 1e3
        record = worker.wait_for_run(run_id, timeout_s=10.0)
    finally:
        worker.stop()
    assert record.status == "aborted" and "worker died" in record.reason
    FIGURES[f"worker SIGKILL ({backend}): outputs zeroed by the backend"] = {
        "time_to_zero_current_ms": round(zeroed_ms, 1),
        "samples_lost": record.lost,
        "samples_recorded": len(record.samples),
    }
    assert record.lost == 0  # every published sample is in the record
    # Zeroed, not left driven: on any host within the second (the <= 100 ms target is
    # measured by `python -m bench stall`; typically ~35 ms).
    assert zeroed_ms < ZEROED_WITHIN_MS


@pytest.mark.parametrize("hardware", ["sim", "das1600-emulated"])
def test_worker_killed_in_the_app_the_run_is_stored_aborted_and_a_restart_is_clean(
    tmp_path, hardware
):
    db_path = tmp_path / "flexlab.db"
    with (
        served_app(tmp_path, hardware=hardware) as (base_url, app),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        run_id, _ = start_long_run(client)
        wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
        worker = app.state.lab.worker
        os.kill(worker.pid, signal.SIGKILL)
        run = wait_for(
            lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r,
            what="the run to be stored",
        )
        record = next(iter(r for r in worker._recorder.runs.values()))
        stored = stored_samples(client, run_id)
        # A new worker follows (tests/test_supervision_process.py), its E-stop latched.
        status = wait_for(
            lambda: (s := client.get("/api/status").json())["worker_alive"] and s,
            what="the new worker",
        )
        refused = client.post("/api/runs", json=LONG_RUN, headers=AUTH)
    assert run["status"] == "aborted" and "worker died" in run["reason"]
    assert status["worker_death"]["outputs_zeroed_by_backend"] is True
    assert refused.status_code == 409 and "worker restarted after" in refused.json()["detail"]
    assert stored == len(record.samples) > 0 and record.lost == 0
    assert integrity(db_path) == "ok"
    FIGURES[f"worker SIGKILL ({hardware}): app"] = {
        "samples_lost": len(record.samples) - stored + record.lost,
        "samples_stored": stored,
    }
    # Restart on the same database: a clean worker, the run stays aborted with its data.
    with (
        served_app(tmp_path, hardware=hardware) as (base_url, _app),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        assert client.get("/api/health").json()["status"] == "ok"
        status = client.get("/api/status").json()
        assert not status["estop"] and status["worker_death"] is None
        assert status["active_run"] is None
        assert client.get(f"/api/runs/{run_id}").json()["status"] == "aborted"
        assert stored_samples(client, run_id) == stored


# -- backend killed ----------------------------------------------------------------------------


def serve(tmp_path, marker, port, hardware="sim", stderr_path=None):
    environment = {
        **{k: v for k, v in os.environ.items() if not k.startswith("FLEXLAB_")},
        "FLEXLAB_DATA_DIR": str(tmp_path),
        "FLEXLAB_DATABASE_URL": f"sqlite:///{tmp_path / 'flexlab.db'}",
        "FLEXLAB_REALTIME": "false",
        "FLEXLAB_PORT": str(port),
        "FLEXLAB_OPERATOR_TOKEN": TOKEN,
        "FLEXLAB_HARDWARE": hardware,
        "FLEXLAB_WATCHDOG_MS": os.environ["FLEXLAB_WATCHDOG_MS"],
        "FLEXLAB_CONFIG_ERROR_TEST": marker,
        **CODE_UNDER_TEST,
    }
    with open(stderr_path or os.devnull, "wb") as stderr:  # the worker inherits it
        return subprocess.Popen(
            [FLEXLAB, "serve"],
            env=environment,
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            start_new_session=True,
        )


def healthy(client):
    try:
        return client.get("/api/health").status_code == 200
    except httpx.TransportError:
        return False


@pytest.mark.parametrize("hardware", ["sim", "das1600-emulated"])
def test_backend_killed_the_worker_zeroes_and_a_restart_marks_the_run_aborted(tmp_path, hardware):
    """Time to zero: from the SIGKILL to the monotonic time the worker reports its DAQ
    zeroed (the emulated card's D/A codes read back), on the worker's stderr."""
    port = free_port()
    marker = f"backend-kill-{hardware}-{os.getpid()}"
    stderr_path = tmp_path / "serve-stderr.txt"
    backend = serve(tmp_path, marker, port, hardware, stderr_path)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
            wait_for(lambda: healthy(client), timeout_s=60.0, what="the server")
            run_id, started = start_long_run(client)
            wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
            workers = [pid for pid in processes_with(marker) if pid != backend.pid]
            assert len(workers) >= 1
            killed = time.monotonic()
            os.kill(backend.pid, signal.SIGKILL)
            backend.wait(10.0)
            wait_for(
                lambda: not set(workers) & set(processes_with(marker)),
                timeout_s=10.0,
                what="the worker to zero and exit",
                every_s=0.002,
            )
            exited_ms = (time.monotonic() - killed) * 1e3
            run_s = killed - started
            report = zeroed_report(stderr_path)
    finally:
        if backend.poll() is None:
            backend.kill()
    assert integrity(tmp_path / "flexlab.db") == "ok"  # opens cleanly before any restart
    assert report is not None, stderr_path.read_text()[-2000:]
    zeroed_at, line = report
    zeroed_ms = (zeroed_at - killed) * 1e3
    assert f"{hardware}: commanded current 0 A" in line
    if hardware == "das1600-emulated":
        assert "D/A codes [0, 0]" in line

    backend = serve(tmp_path, marker, port, hardware)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
            wait_for(lambda: healthy(client), timeout_s=60.0, what="the restarted server")
            run = client.get(f"/api/runs/{run_id}").json()
            stored = stored_samples(client, run_id)
            status = client.get("/api/status").json()
    finally:
        backend.send_signal(signal.SIGINT)
        backend.wait(30.0)
    assert run["status"] == "aborted" and run["reason"] == "interrupted: flexlab restarted"
    assert not status["estop"] and status["worker_alive"] and status["active_run"] is None
    lost_s = run_s - stored * PERIOD_S
    FIGURES[f"backend SIGKILL ({hardware})"] = {
        "time_to_zero_current_ms": round(zeroed_ms, 1),
        "worker_gone_ms (upper bound, /proc polled)": round(exited_ms, 1),
        "run_s_before_kill": round(run_s, 2),
        "samples_stored": stored,
        "data_lost_s (upper bound)": max(round(lost_s, 2), 0.0),
    }
    assert stored > 0 and 0.0 < zeroed_ms < ZEROED_WITHIN_MS  # <= 100 ms: bench stall
    assert exited_ms < 2000.0
    assert lost_s < 3.0  # flush every 1 s + persister poll 0.2 s, on a loaded machine


# -- disk full while recording -----------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A real 4 MiB tmpfs (we are root in this sandbox), unmounted afterwards."""
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(folder: Path, leave_bytes: int) -> Path:
    """A file that leaves about `leave_bytes` free on the filesystem of `folder`."""
    filler = folder / "filler"
    stats = os.statvfs(folder)
    free = stats.f_bavail * stats.f_frsize
    with open(filler, "wb") as f:
        f.write(b"\0" * max(free - leave_bytes, 0))
    return filler


def test_disk_full_while_recording_estops_keeps_the_flushed_data_and_the_db_opens(
    tmp_path, small_disk
):
    db_path = small_disk / "flexlab.db"
    url = f"sqlite:///{db_path}"
    with (
        served_app(tmp_path, database_url=url) as (base_url, app),
        httpx.Client(base_url=base_url, timeout=30.0) as client,
    ):
        run_id, _ = start_long_run(client)
        wait_for(lambda: stored_samples(client, run_id) > 0, what="a first flush")
        filler = fill(small_disk, leave_bytes=8 * 1024)
        filled = time.monotonic()
        status = wait_for(
            lambda: (s := client.get("/api/status").json())["estop_reason"] and s,
            timeout_s=30.0,
            what="the E-stop",
        )
        estopped_ms = (time.monotonic() - filled) * 1e3
        samples = app.state.lab.worker.read_samples(0)
        effort = samples.column("effort")
        flags = samples.column("flags").astype(int)
        run_flag = samples.column("run_id")
        stored_while_full = stored_samples(client, run_id)
        filler.unlink()  # space again: the buffered data and the abort are written
        run = wait_for(
            lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r,
            what="the run to be closed",
        )
        stored = stored_samples(client, run_id)
    assert "recording failed" in status["estop_reason"]
    assert "full" in status["estop_reason"]
    assert run["status"] == "aborted" and "recording failed" in run["reason"]
    first_estop = int((flags & FLAG_ESTOP).argmax())
    assert flags[first_estop] & FLAG_ESTOP and (effort[first_estop:] == 0.0).all()
    recorded = int((run_flag > 0).sum())
    assert stored == recorded and stored_while_full <= stored
    assert integrity(db_path) == "ok"
    FIGURES["disk full while recording (sim)"] = {
        "time_to_zero_current_ms (disk full -> E-stop)": round(estopped_ms, 1),
        "ticks_to_zero_after_estop": 0,
        "samples_stored_while_full": stored_while_full,
        "samples_stored_after_space_returned": stored,
        "samples_lost": recorded - stored,
    }
