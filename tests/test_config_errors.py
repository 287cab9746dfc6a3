"""Configuration errors end `flexlab serve` with one clear line and exit status 1: no
traceback, and no hardware worker left behind. Each case is a real `flexlab serve`
process; the processes it may have spawned are found afterwards by a marker in their
environment (a spawned worker inherits it)."""

import json
import os
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from backend.app.settings import REQUIRED_CALIBRATION, Settings
from backend.cli import main
from hardware.sensors import SensorCalibration

FLEXLAB = str(Path(sys.executable).with_name("flexlab"))
CODE_UNDER_TEST = {"PYTHONPATH": str(Path(__file__).resolve().parents[1])}
"""For `flexlab` children: this checkout's code, not the one the venv was installed from."""
MARKER = "FLEXLAB_CONFIG_ERROR_TEST"


def processes_with(marker_value: str) -> list[int]:
    """Pids of live processes whose environment carries MARKER=marker_value."""
    needle = f"{MARKER}={marker_value}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            environ = Path(f"/proc/{entry}/environ").read_bytes()
            state = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in environ.split(b"\0") and state not in ("Z", "X"):
            found.append(int(entry))
    return found


def environment(tmp_path, marker, env):
    return {
        **{k: v for k, v in os.environ.items() if not k.startswith("FLEXLAB_")},
        "FLEXLAB_DATA_DIR": str(tmp_path),
        "FLEXLAB_DATABASE_URL": f"sqlite:///{tmp_path / 'flexlab.db'}",
        "FLEXLAB_REALTIME": "false",
        "FLEXLAB_PORT": str(free_port()),
        MARKER: marker,
        **CODE_UNDER_TEST,
        **env,
    }


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def assert_one_clear_line(status, output, leftover, *words, command="serve"):
    assert status == 1, output
    assert "Traceback" not in output and 'File "' not in output, output
    errors = [line for line in output.splitlines() if "error:" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith(f"flexlab {command}: error: "), output
    for word in words:
        assert word in errors[0], (word, errors[0])
    assert leftover == [], f"processes left running: {leftover}"


BAD_SETTINGS = [
    ({"FLEXLAB_DAS1600_BASE_ADDRESS": "0x305"}, ["FLEXLAB_DAS1600_BASE_ADDRESS", "0x10"]),
    ({"FLEXLAB_DAS1600_BASE_ADDRESS": "banana"}, ["FLEXLAB_DAS1600_BASE_ADDRESS"]),
    ({"FLEXLAB_DAS1600_BASE_ADDRESS": "0x1000"}, ["FLEXLAB_DAS1600_BASE_ADDRESS"]),
    ({"FLEXLAB_CALIBRATION": "{garbled"}, ["FLEXLAB_CALIBRATION", "JSON"]),
    ({"FLEXLAB_CALIBRATION": '{"angle_v_per_rad": 0}'}, ["FLEXLAB_CALIBRATION"]),
    ({"FLEXLAB_CALIBRATION": '{"angle_gain": 2}'}, ["FLEXLAB_CALIBRATION", "angle_gain"]),
    ({"FLEXLAB_CALIBRATION": '{"angle_v_per_rad": "x"}'}, ["FLEXLAB_CALIBRATION"]),
    ({"FLEXLAB_CALIBRATION": "[1, 2]"}, ["FLEXLAB_CALIBRATION"]),
    ({"FLEXLAB_HARDWARE": "labjack"}, ["FLEXLAB_HARDWARE"]),
    ({"FLEXLAB_DAS1600_CHANNELS": '{"angle": 1}'}, ["FLEXLAB_DAS1600_CHANNELS", "four different"]),
    ({"FLEXLAB_DAS1600_CHANNELS": '{"pot": 0}'}, ["FLEXLAB_DAS1600_CHANNELS", "pot", "known"]),
    ({"FLEXLAB_DAS1600_CHANNELS": '{"angle": 16}'}, ["FLEXLAB_DAS1600_CHANNELS", "0..15"]),
    ({"FLEXLAB_DAS1600_DAC_RANGE_V": "[0, 7]"}, ["FLEXLAB_DAS1600_DAC_RANGE_V", "(0.0, 10.0)"]),
    ({"FLEXLAB_MOTOR": '{"direction": "sideways"}'}, ["FLEXLAB_MOTOR", "sideways"]),
    ({"FLEXLAB_MOTOR": '{"amps_per_volt": 0.1}'}, ["FLEXLAB_MOTOR", "D/A range"]),
    ({"FLEXLAB_MOTOR": '{"throttle": 1}'}, ["FLEXLAB_MOTOR", "throttle", "known"]),
    ({"FLEXLAB_HARDWARE": "das1600"}, ["FLEXLAB_CALIBRATION", "das1600", "angle_v_per_rad"]),
    (
        {"FLEXLAB_HARDWARE": "das1600", "FLEXLAB_CALIBRATION": '{"angle_v_per_rad": 2}'},
        ["FLEXLAB_CALIBRATION", "missing speed_v_per_rad_s"],
    ),
    (
        {"FLEXLAB_HARDWARE": "das1600", "FLEXLAB_CALIBRATION": '{"tip_v_per_rad": 2}'},
        ["FLEXLAB_CALIBRATION", "tip_v_per_rad"],
    ),
    ({"FLEXLAB_HOST": "no-such-host.invalid"}, ["FLEXLAB_HOST"]),
    ({"FLEXLAB_HOST": "0.0.0.0"}, ["FLEXLAB_OPERATOR_TOKEN", "0.0.0.0"]),
]


@pytest.mark.parametrize(
    ("env", "words"), BAD_SETTINGS, ids=[" ".join(env.values()) for env, _ in BAD_SETTINGS]
)
def test_a_bad_setting_is_one_line_naming_the_variable(tmp_path, monkeypatch, capsys, env, words):
    """In this process (the settings are checked before anything starts)."""
    for name, value in environment(tmp_path, "in-process", env).items():
        if name.startswith("FLEXLAB_"):
            monkeypatch.setenv(name, value)
    status = main(["serve"])
    captured = capsys.readouterr()
    assert_one_clear_line(status, captured.out + captured.err, [], *words)


def test_empty_calibration_means_the_default(monkeypatch):
    monkeypatch.setenv("FLEXLAB_CALIBRATION", "")
    assert Settings().calibration == {}


@pytest.mark.parametrize("hardware", ["sim", "das1600-emulated"])
def test_the_simulated_rigs_keep_the_default_calibration(hardware):
    daq = Settings(hardware=hardware).daq_config()
    assert daq.calibration == SensorCalibration()


def test_the_real_rig_takes_its_calibration_offsets_defaulting_to_zero():
    gains = {name: 1.5 for name in REQUIRED_CALIBRATION}
    daq = Settings(hardware="das1600", calibration=gains).daq_config()
    assert daq.calibration == SensorCalibration(**gains)


LOOP_CASES = [
    (
        "das1600-emulated",
        {"FLEXLAB_DAS1600_BASE_ADDRESS": "0x123"},
        ["FLEXLAB_DAS1600_BASE_ADDRESS", "0x123"],
    ),
    ("das1600", {}, ["FLEXLAB_CALIBRATION", "das1600"]),
]


@pytest.mark.parametrize(("backend", "env", "words"), LOOP_CASES, ids=["address", "calibration"])
def test_flexlab_loop_refuses_the_settings_the_server_refuses(
    tmp_path, monkeypatch, capsys, backend, env, words
):
    for name, value in environment(tmp_path, "in-process", env).items():
        if name.startswith("FLEXLAB_"):
            monkeypatch.setenv(name, value)
    status = main(["loop", "--backend", backend, "--duration", "0.1"])
    captured = capsys.readouterr()
    assert_one_clear_line(status, captured.out + captured.err, [], *words, command="loop")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """Every case below as a real `flexlab serve`, started together (bounded): name ->
    (exit status, output, pids left running with the case's marker)."""
    root = tmp_path_factory.mktemp("config-errors")
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    cases = {
        "garbled calibration": {"FLEXLAB_CALIBRATION": "{garbled"},
        "database unreachable": {
            "FLEXLAB_DATABASE_URL": f"postgresql://flexlab:s3cret@127.0.0.1:{free_port()}/x"
        },
        "port in use": {"FLEXLAB_PORT": str(port)},
        "das1600 cannot open": {
            "FLEXLAB_HARDWARE": "das1600",
            "FLEXLAB_CALIBRATION": json.dumps(dict.fromkeys(REQUIRED_CALIBRATION, 2.0)),
        },
    }
    started = {}
    for name, env in cases.items():
        folder = root / name.replace(" ", "-")
        folder.mkdir()
        marker = uuid.uuid4().hex
        process = subprocess.Popen(
            [FLEXLAB, "serve"],
            env=environment(folder, marker, env),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=folder,
        )
        started[name] = (process, marker)
    results = {}
    try:
        for name, (process, marker) in started.items():
            output, _ = process.communicate(timeout=90)
            results[name] = (process.returncode, output, processes_with(marker))
    finally:
        taken.close()
        for process, _ in started.values():
            process.kill()
    return results | {"port": port}


def test_a_bad_setting_in_a_real_process_is_one_line(served):
    assert_one_clear_line(*served["garbled calibration"], "FLEXLAB_CALIBRATION", "JSON")


def test_an_unreachable_database_is_one_line_with_the_password_hidden(served):
    status, output, leftover = served["database unreachable"]
    assert_one_clear_line(status, output, leftover, "cannot connect to database", "***")
    assert "s3cret" not in output


def test_a_port_in_use_is_one_line_and_no_worker_is_started(served):
    status, output, leftover = served["port in use"]
    assert_one_clear_line(status, output, leftover, f"127.0.0.1:{served['port']}", "in use")
    assert "startup" not in output  # refused before the app (and its worker) started


def test_a_das1600_that_cannot_open_is_one_line_and_the_worker_is_gone(served):
    """No /dev/port on this machine (or, on a machine with one, no board at 0x300)."""
    status, output, leftover = served["das1600 cannot open"]
    assert_one_clear_line(status, output, leftover)
    assert "/dev/port" in output or "0x300" in output
