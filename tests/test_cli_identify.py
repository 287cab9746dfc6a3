"""`flexlab identify`: JSON keys of issue 6 §5, CSV round trip, clear errors."""

from __future__ import annotations

import json

import pytest

from backend.cli import main


def run_json(capsys, *argv: str) -> dict:
    assert main(["identify", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_rigid_from_a_saved_run_matches_the_simulated_one(tmp_path, capsys):
    """Issue 6 §5: first_order {b1, a1, residual}, second_order {b1, a2, a3, residual};
    a run saved as CSV and read back gives the same fits."""
    path = tmp_path / "rigid.csv"
    simulated = run_json(capsys, "rigid", "--simulate", "--save", str(path), "--seed", "1")
    recorded = run_json(capsys, "rigid", "--csv", str(path))
    for key, names in (("first_order", ("b1", "a1")), ("second_order", ("b1", "a2", "a3"))):
        for name in (*names, "residual", "fit_percent", "rms_phase_deg"):
            assert recorded[key][name] == pytest.approx(simulated[key][name], rel=1e-4)
    fit = recorded["friction_compensated"]
    assert fit["b1"] == pytest.approx(9.5097, rel=0.05)
    assert fit["kinetic_a"] == 0.22 and fit["friction_source"] == "thesis Eq 2-19 default"
    assert len(recorded["speed_response"]["frequency_hz"]) == 5
    # The friction `flexlab identify friction` found, passed on:
    given = run_json(capsys, "rigid", "--csv", str(path), "--kinetic-a", "0.2203")
    assert given["first_order"] == recorded["first_order"]
    assert given["friction_compensated"]["kinetic_a"] == 0.2203
    assert given["friction_compensated"]["friction_source"] == "command line"
    assert given["friction_compensated"]["viscous_source"] == "thesis Eq 2-19 default"


def test_strain_reports_the_fitted_modes(capsys):
    out = run_json(
        capsys, "strain", "--simulate", "--no-backlash", "--f-min", "5", "--points", "40"
    )
    for key, hz in (("base", [8.5, 22.0, 46.0]), ("second", [8.5, 21.0])):
        assert [m["frequency_hz"] for m in out[key]["modes"]] == pytest.approx(hz, rel=0.03)
    assert out["experiment_s"] > 0.0


def test_friction_reports_breakaway_and_kinetic_current(capsys):
    out = run_json(capsys, "friction", "--simulate", "--seed", "2")
    assert out["breakaway_a"] == pytest.approx(0.32, rel=0.1)
    assert out["kinetic_a"] == pytest.approx(0.22, rel=0.1)
    assert [d["direction"] for d in out["directions"]] == [1, -1]


def test_a_step_response_is_no_square_wave_run(tmp_path, capsys):
    """A `flexlab simulate --csv` step response (10 s) is refused with the reason."""
    path = tmp_path / "step.csv"
    assert main(["simulate", "--csv", str(path), "--json"]) == 0
    capsys.readouterr()
    assert main(["identify", "rigid", "--csv", str(path)]) == 1
    assert "not 2 periods of 10 s" in capsys.readouterr().err


def test_a_csv_with_other_columns_is_refused(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("t,angle\n0,0\n0.003,0\n")
    assert main(["identify", "strain", "--csv", str(path)]) == 1
    assert "header must be t,reference,angle" in capsys.readouterr().err


def test_a_run_of_another_plan_is_refused(tmp_path, capsys):
    """The plan flags must be those the run was recorded with."""
    path = tmp_path / "multisine.csv"
    argv = ["identify", "multisine", "--no-backlash"]
    assert main([*argv, "--simulate", "--save", str(path), "--json"]) == 0
    capsys.readouterr()
    assert main([*argv, "--peak", "3", "--csv", str(path)]) == 1
    assert "does not follow the plan" in capsys.readouterr().err


def test_save_needs_simulate(tmp_path, capsys):
    assert main(["identify", "friction", "--csv", "x.csv", "--save", "y.csv"]) == 1
    assert "--save needs --simulate" in capsys.readouterr().err
