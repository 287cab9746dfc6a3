"""`flexlab loop`: a short real-time run's metrics and timing, CSV, clear errors."""

import json

import numpy as np
import pytest

from backend.app.settings import REQUIRED_CALIBRATION
from backend.cli import main, parser
from backend.cli.loop import worker_config
from backend.control.pd import PDGains


def test_loop_prints_the_run_metrics_and_timing_as_json(capsys, tmp_path):
    csv = tmp_path / "run.csv"
    argv = ["loop", "--duration", "0.6", "--step-deg", "20", "--kp", "2.9", "--kd", "1.4"]
    assert main([*argv, "--json", "--csv", str(csv), "--no-noise"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "completed" and data["controller"] == "pd"
    assert data["gains"] == {"kp": 2.9, "kd": 1.4}
    assert data["peak_current_a"] > 0.5 and data["iae"] > 0.0
    timing = data["timing"]
    assert set(timing) == {
        "lateness_p50_ms",
        "lateness_p99_ms",
        "lateness_max_ms",
        "overruns",
        "ticks",
    }
    assert timing["ticks"] == 201
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    header = csv.read_text().splitlines()[0]
    assert header == "t,reference,angle,speed,base_strain,second_strain,effort"
    assert table.shape == (201, 7)
    # Tick k runs at slot k * 3 ms; a deadline already past when a tick ends (an overrun,
    # which a loaded machine can cause) is skipped, never caught up, so t stays on the grid
    # and jumps a slot only where an overrun was counted.
    slots = table[:, 0] / 0.003
    np.testing.assert_allclose(slots, np.round(slots), atol=1e-6)
    steps = np.diff(np.round(slots))
    assert table[0, 0] == 0.0 and np.all(steps >= 1)
    assert np.count_nonzero(steps > 1) <= timing["overruns"]


def test_loop_takes_the_daq_settings_of_the_server(monkeypatch, capsys):
    """FLEXLAB_DAS1600_BASE_ADDRESS reaches the card: the emulated one decodes only it."""
    monkeypatch.setenv("FLEXLAB_DAS1600_BASE_ADDRESS", "0x320")
    args = parser().parse_args(["loop", "--backend", "das1600-emulated"])
    assert worker_config(args).daq.das1600.base_address == 0x320
    argv = ["loop", "--backend", "das1600-emulated", "--duration", "0.3", "--json"]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "completed"


def test_a_step_without_room_before_the_soft_limit_is_refused_before_the_worker_starts(capsys):
    assert main(["loop", "--step-deg", "250", "--duration", "3", "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip() == (
        "flexlab loop: error: --step-deg: target 250.0 deg is beyond the soft limit +180 deg"
    )


def test_a_controlled_stop_before_the_soft_limit_stops_the_run_and_exits_1(capsys):
    """PD kp 11 toward 170 deg would overshoot past the +-180 deg soft limit: the worker
    brakes it inside, the report says why, and the command fails (the gains in effect are
    reported)."""
    argv = ["loop", "--step-deg", "170", "--kp", "11", "--duration", "3", "--json", "--no-noise"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert data["status"] == "stopped" and data["reason"].startswith("soft limit approach")
    assert data["gains"] == {**vars(PDGains()), "kp": 11.0}
    assert captured.err.startswith("flexlab loop: error: the run was stopped: soft limit approach")


def test_das1600_without_dev_port_is_one_clear_line(capsys, monkeypatch):
    monkeypatch.setenv("FLEXLAB_CALIBRATION", json.dumps(dict.fromkeys(REQUIRED_CALIBRATION, 2.0)))
    assert main(["loop", "--backend", "das1600", "--duration", "0.1"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("flexlab loop: error: the das1600 backend cannot start:")
    assert "/dev/port" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controller", "lqr", "--kp", "1"], "--kp does not apply to controller lqr"),
        (["--duration", "0"], "argument --duration: must be positive"),
    ],
)
def test_bad_flags_name_the_flag(capsys, argv, message):
    try:
        code = main(["loop", *argv])
    except SystemExit as exc:
        code = exc.code
    assert code != 0 and message in capsys.readouterr().err
