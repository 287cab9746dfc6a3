"""`flexlab identify`: JSON keys, CSV round trip, clear errors."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from garbage_gears import GARBAGE_DELAY, assert_garbage_reasons, garbage_run

from backend.cli import main
from backend.identification.driver import run_plan
from backend.identification.plans import SteppedSinePlan
from backend.simulation.runner import COLUMNS
from hardware.plant import Plant, PlantOptions


def run_json(capsys, *argv: str, code: int = 0) -> dict:
    assert main(["identify", *argv, "--json"]) == code
    return json.loads(capsys.readouterr().out)


def test_rigid_from_a_saved_run_matches_the_simulated_one(tmp_path, capsys):
    """`first_order` {b1, a1, residual}, second_order {b1, a2, a3, residual};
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
    """On the default simulator (backlash with the gear film on) the modes of
    Eq 2-11/2-15 within 3 %; `--gear-model rigid` reaches the plant, whose floating gears
    hide them (base modes found at 7.8, 41, 48 Hz): the gate rejects that fit, exit 3."""
    short = ["strain", "--simulate", "--f-min", "5", "--points", "40"]
    out = run_json(capsys, *short)
    for key, hz in (("base", [8.5, 22.0, 46.0]), ("second", [8.5, 21.0])):
        assert [m["frequency_hz"] for m in out[key]["modes"]] == pytest.approx(hz, rel=0.03)
    assert out["experiment_s"] > 0.0
    rigid = run_json(capsys, *short, "--gear-model", "rigid", code=3)
    assert rigid["verdict"] == "rejected"
    assert [m["frequency_hz"] for m in rigid["base"]["modes"]] != pytest.approx(
        [8.5, 22.0, 46.0], rel=0.03
    )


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
    """The plan flags must be those the run was recorded with. (A short plan, that of
    test_a_good_fit_s_verdict_is_completed: the refusal is the same for any plan.)"""
    path = tmp_path / "multisine.csv"
    argv = ["identify", "multisine", "--no-backlash", "--f-min", "3", "--components", "40"]
    argv += ["--delay-samples", "0"]
    assert main([*argv, "--simulate", "--save", str(path), "--json"]) == 0
    capsys.readouterr()
    assert main([*argv, "--peak", "3", "--csv", str(path)]) == 1
    assert "does not follow the plan" in capsys.readouterr().err


def test_save_needs_simulate(tmp_path, capsys):
    assert main(["identify", "friction", "--csv", "x.csv", "--save", "y.csv"]) == 1
    assert "--save needs --simulate" in capsys.readouterr().err


TABLE_2_2_HZ = {"base": [8.5, 22.0, 46.0], "second": [8.5, 21.0]}
"""The 0 g modes of G_2 and G_3 (Eq 2-11, 2-15; Tables 2-2/2-3) [Hz]."""


def assert_table_modes(out: dict) -> None:
    """Every 0 g mode frequency within 3 % of the table (the acceptance tolerance)."""
    for key, hz in TABLE_2_2_HZ.items():
        assert [m["frequency_hz"] for m in out[key]["modes"]] == pytest.approx(hz, rel=0.03)


def cli_json(*argv: str) -> dict:
    """`flexlab identify ARGV --json` (exit 0) outside capsys: for a module's fixture."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["identify", *argv, "--json"]) == 0
    return json.loads(out.getvalue())


STRAIN_SHORT = ["--no-backlash", "--f-min", "5", "--points", "40"]


@pytest.fixture(scope="module")
def late_run(tmp_path_factory):
    """late -> (the CSV of `identify strain --simulate` on STRAIN_SHORT recorded `late`
    ticks late, its `--csv` analysis with the delay estimated), each made once: the delay
    test and the DFT cross-check read the same late = 0 run and analysis."""
    made: dict[int, tuple] = {}

    def get(late: int) -> tuple:
        if late not in made:
            path = tmp_path_factory.mktemp(f"late-{late}") / "late.csv"
            delay = ["--delay-samples", str(late)]
            cli_json("strain", "--simulate", *STRAIN_SHORT, *delay, "--save", str(path))
            made[late] = path, cli_json("strain", "--csv", str(path), *STRAIN_SHORT[1:])
        return made[late]

    return get


@pytest.mark.parametrize("late", [0, 1])
def test_a_recording_s_delay_is_found_without_the_flag(capsys, late_run, late):
    """`identify strain --csv FILE --json` on a run recorded `late` ticks late
    (a rig's delay beyond the hold) finds the delay itself and is not biased by it."""
    path, out = late_run(late)
    assert out["delay_samples"] == late and out["delay_estimated"] is True
    assert min(out["delay_residuals"], key=out["delay_residuals"].get) == str(late)
    assert_table_modes(out)
    argv = ["identify", "strain", "--csv", str(path), *STRAIN_SHORT[1:], "--delay-samples", "0"]
    # given a delay the data do not have, the fit fails the quality gate.
    assert main([*argv, "--json"]) == (3 if late else 0)
    given = json.loads(capsys.readouterr().out)
    assert given["delay_samples"] == 0 and given["delay_estimated"] is False
    assert given["verdict"] == ("rejected" if late else "completed")


def test_the_json_carries_the_dft_cross_check(late_run):
    """Each response's points carry the plain-DFT estimate beside the RLS one; near the
    first resonance (within 10 dB of the peak) they agree within 0.5 dB and 3 deg (see
    test_the_dft_cross_check_agrees_with_rls_where_the_signal_is_strong). The JSON of
    `identify strain` on STRAIN_SHORT's simulated run (saved, analysed from its CSV)."""
    _, out = late_run(0)
    for key in ("base_response", "second_response"):
        points = out[key]
        mag, dft_mag = np.array(points["magnitude_db"]), np.array(points["dft_magnitude_db"])
        phase, dft_phase = np.array(points["phase_deg"]), np.array(points["dft_phase_deg"])
        assert len(dft_mag) == len(dft_phase) == len(points["frequency_hz"]) == 40
        strong = mag > mag.max() - 10.0
        assert np.max(np.abs(dft_mag - mag)[strong]) < 0.5
        assert np.max(np.abs((dft_phase - phase + 180.0) % 360.0 - 180.0)[strong]) < 3.0


def write_run(path, s) -> None:
    table = np.column_stack([getattr(s, c) for c in COLUMNS])
    np.savetxt(path, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def test_a_stepped_sine_of_another_schedule_is_described_by_frequencies_hz(tmp_path, capsys):
    """A file from elsewhere: 30 sines 6-55 Hz, 2 s settling, 3 A (none of flexlab's
    defaults) analyses once `--frequencies-hz` (comma-separated and repeated), `--settle`
    and `--amplitude` describe it; without them the refusal names those flags."""
    freqs = [float(f) for f in np.geomspace(6.0, 55.0, 30)]
    plan = SteppedSinePlan(tuple(freqs), 3.0, settle_s=2.0)
    path = tmp_path / "elsewhere.csv"
    write_run(path, run_plan(plan, Plant(0, options=PlantOptions(backlash=False), seed=6)))
    half = len(freqs) // 2
    listed = [
        "--frequencies-hz",
        ",".join(f"{f!r}" for f in freqs[:half]),
        "--frequencies-hz",
        ",".join(f"{f!r}" for f in freqs[half:]),
    ]
    out = run_json(
        capsys, "strain", "--csv", str(path), *listed, "--settle", "2", "--amplitude", "3"
    )
    assert_table_modes(out)
    assert out["base_response"]["frequency_hz"] == pytest.approx(plan.frequencies_hz)
    assert main(["identify", "strain", "--csv", str(path)]) == 1
    err = capsys.readouterr().err
    assert "--frequencies-hz" in err and "--settle" in err and "--amplitude" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("5,x", "not a number: 'x'"),
        ("5,0", "must be in (0, 83.3333) Hz"),
        ("90", "must be in (0, 83.3333) Hz"),
        ("5,nan", "must be finite"),
        ("5,7,5", "5 Hz given twice"),
    ],
)
def test_bad_frequencies_hz_exit_2_with_one_line(capsys, value, message):
    with pytest.raises(SystemExit) as exc:
        main(["identify", "strain", "--simulate", "--frequencies-hz", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "--frequencies-hz" in err
    assert len(err.strip().splitlines()) == 1


def test_a_rejected_fit_prints_the_verdict_and_exits_3(tmp_path, capsys):
    """The rigid gears' multisine (tests/garbage_gears.py) analysed from its
    CSV: the report ends with the verdict `rejected` and the gate's reasons (the app's),
    and the exit status is 3; `--help` says so."""
    path = tmp_path / "garbage.csv"
    write_run(path, garbage_run())
    argv = ["identify", "multisine", "--csv", str(path), "--delay-samples", str(GARBAGE_DELAY)]
    assert main(argv) == 3
    lines = capsys.readouterr().out.splitlines()
    verdict = next(i for i, line in enumerate(lines) if line.split() == ["verdict", "rejected"])
    reasons = lines[verdict + 1 :]
    assert all(line.startswith("  - ") for line in reasons)
    assert_garbage_reasons([line[4:] for line in reasons])
    assert main([*argv, "--json", "--min-fit-percent", "10"]) == 3
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "rejected"  # G_3's fit (12 %) passes 10 %: only G_2's reasons
    assert out["rejection_reasons"] == [line[4:].replace("90 %", "10 %") for line in reasons[:-1]]
    with pytest.raises(SystemExit):
        main(["identify", "--help"])
    assert "3 the fit was rejected by the quality gate" in " ".join(capsys.readouterr().out.split())


def test_a_good_fit_s_verdict_is_completed(capsys):
    out = run_json(
        capsys,
        "multisine",
        "--simulate",
        "--no-backlash",
        "--f-min",
        "3",
        "--components",
        "40",
        "--delay-samples",
        "0",
    )
    assert out["verdict"] == "completed" and out["rejection_reasons"] == []
