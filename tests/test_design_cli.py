"""CLI contract: `flexlab design pd|lqr`, `flexlab analyze`, simulate's gains."""

import json

import numpy as np
import pytest

from backend.cli import main, parser
from backend.cli.design import MAX_GRID
from backend.control.registry import CONTROLLERS

EQ_4_5 = [2.72, 1.29, 0.40, 0.0, 0.0, 1.03, 0.05, 0.0008, 0.0]


def run_json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_design_lqr_gives_eq_4_5(capsys):
    data = run_json(capsys, ["design", "lqr", "--payload", "0", "--json"])
    assert len(data["K"]) == 9
    np.testing.assert_allclose(data["K"], EQ_4_5, atol=0.006)  # as tests/test_design_lqr.py


def test_design_lqr_weights_and_period_are_overridable(capsys):
    thesis = run_json(capsys, ["design", "lqr", "--json"])["K"]
    heavier = run_json(capsys, ["design", "lqr", "--q", "20,0,0,0,0,0,0,0,0", "--json"])["K"]
    assert heavier[0] > thesis[0]
    slower = run_json(capsys, ["design", "lqr", "--ts", "0.01", "--json"])["K"]
    assert slower != thesis


def test_design_pd_keys_and_boundary(capsys):
    argv = ["design", "pd", "--payload", "0", "--step-deg", "100", "--linear", "--grid", "10"]
    data = run_json(capsys, [*argv, "--json"])
    assert data.keys() == {"kp", "kd", "iae", "peak_current_a", "overshoot", "settling_time_s"}
    assert data["peak_current_a"] <= 5.0 and data["kp"] == pytest.approx(2.5)
    raised = run_json(capsys, [*argv, "--current-limit-a", "10", "--kp-max", "6", "--json"])
    assert raised["kp"] > 2.9 and raised["iae"] < data["iae"]


@pytest.mark.parametrize(
    ("controller", "extra", "stable"),
    [
        ("pd", [], True),
        ("pidp", [], True),
        ("pidp", ["--no-lpf"], False),
        ("lqr", [], True),
        ("lqr", ["--observer", "difference"], False),
    ],
)
def test_analyze_contract(capsys, controller, extra, stable):
    data = run_json(capsys, ["analyze", "--controller", controller, *extra, "--json"])
    assert data.keys() == {
        "stable",
        "gain_margin",
        "phase_margin_deg",
        "closed_loop_poles",
        "mode_damping",
    }
    assert data["stable"] is stable
    assert data["stable"] == all(np.hypot(*p) < 1.0 for p in data["closed_loop_poles"])
    assert [set(m) for m in data["mode_damping"]] == [{"frequency_hz", "damping"}] * 5


def test_analyze_takes_gain_flags(capsys):
    base = ["analyze", "--controller", "pidp", "--json"]
    low = run_json(capsys, [*base, "--ks", "0.3", "--kb", "0.2", "--no-lpf"])
    assert low["stable"] is True  # small strain gains survive without the filter


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["analyze", "--controller", "pd", "--ki", "1"], "--ki"),
        (["analyze", "--controller", "lqr", "--no-lpf"], "--no-lpf"),
        (["analyze", "--controller", "pidp", "--lpf-hz", "400"], "--lpf-hz"),
        (["simulate", "--controller", "pid", "--ks", "1", "--duration", "1"], "--ks"),
        (["design", "lqr", "--q", "1,2"], "--q"),
    ],
)
def test_bad_values_exit_non_zero_naming_the_flag(capsys, argv, flag):
    assert main(argv) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["analyze", "--kp", "nan"], "--kp"),
        (["design", "pd", "--step-deg", "0"], "--step-deg"),
        (["design", "pd", "--grid", "100000"], "--grid"),
        (["design", "pd", "--grid", str(MAX_GRID + 1)], "--grid"),
        (["design", "pd", "--grid", "1"], "--grid"),
    ],
)
def test_bad_flag_value_is_an_argparse_error(capsys, argv, flag):
    """--grid is bounded to MAX_GRID = 100 points per axis (10 000 runs) before any run."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err


def test_the_largest_grid_is_accepted():
    assert parser().parse_args(["design", "pd", "--grid", str(MAX_GRID)]).grid == 100


def test_simulate_runs_every_controller(capsys):
    for controller in CONTROLLERS:
        argv = ["simulate", "--controller", controller, "--duration", "1", "--json"]
        data = run_json(capsys, argv)
        assert data["controller"] == controller and data["peak_current_a"] <= 5.0
