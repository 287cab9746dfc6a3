"""`flexlab simulate` and `flexlab demo`: the CLI contract."""

import csv
import json

import pytest

from backend.cli import main, parser
from backend.cli.simulate import MAX_DURATION_S

METRICS = {
    "iae",
    "overshoot",
    "settling_time_s",
    "steady_state_error_deg",
    "peak_current_a",
    "base_strain_peak_v",
    "second_strain_peak_v",
    "second_strain_settling_time_s",
}


def test_json_output_holds_every_metric(capsys):
    argv = "simulate --payload 0 --controller pd --kp 1.3 --kd 0.62 --step-deg 100"
    assert main([*argv.split(), "--duration", "5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data.keys() >= METRICS
    assert data["gains"] == {"kp": 1.3, "kd": 0.62}
    assert 1.5 < data["iae"] < 3.0


def test_switches_reach_the_plant(capsys):
    base = ["simulate", "--kp", "1.3", "--kd", "0.62", "--duration", "6", "--json"]
    main([*base, "--no-friction", "--no-backlash", "--no-noise"])
    linear = json.loads(capsys.readouterr().out)
    main(base)
    full = json.loads(capsys.readouterr().out)
    assert linear["overshoot"] > 0.08 > full["overshoot"]
    assert linear["friction"] is False and full["friction"] is True


def test_the_gear_model_reaches_the_plant(capsys):
    """--gear-model: the PD 2.9/1.4 step of Figure 2-31 on the lubricated gears
    (the default) and on the thesis's rigid ones: the film formed under the 5 A start
    delays the gears' swap after the effort reverses, so the runs differ; the report
    names the model."""
    base = ["simulate", "--duration", "3", "--json", "--no-noise"]
    runs = {}
    for model in ("rigid", None):
        main(base + (["--gear-model", model] if model else []))
        runs[model] = json.loads(capsys.readouterr().out)
    assert runs["rigid"]["gear_model"] == "rigid" and runs[None]["gear_model"] == "lubricated"
    metrics = [{k: v for k, v in run.items() if k != "gear_model"} for run in runs.values()]
    assert metrics[0] != metrics[1]


def test_csv_has_the_contract_columns(tmp_path, capsys):
    path = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "1", "--csv", str(path), "--seed", "4"]) == 0
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "reference", "angle", "speed", "base_strain", "second_strain", "effort"]
    assert len(rows) == 1 + 334
    assert float(rows[-1][0]) == pytest.approx(0.999)  # 333 whole periods of 3 ms


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--payload", "5"], "--payload"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--kp", "nan"], "--kp"),
        (["--step-deg", "inf"], "--step-deg"),
        (["--step-deg", "0"], "--step-deg"),
        (["--duration", "1e12"], "--duration"),
        (["--duration", "3600.001"], "--duration"),
        (["--seed", "-3"], "--seed"),
        (["--controller", "magic"], "--controller"),
        (["--gear-model", "compliant"], "--gear-model"),
    ],
)
def test_invalid_values_exit_non_zero_with_one_line_naming_the_flag(argv, flag, capsys):
    """Durations above MAX_DURATION_S (one hour) are refused before any memory is taken."""
    with pytest.raises(SystemExit) as exc:
        main(["simulate", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert flag in err


def test_the_longest_duration_is_accepted(capsys):
    args = parser().parse_args(["simulate", "--duration", str(MAX_DURATION_S)])
    assert args.duration == 3600.0


@pytest.mark.parametrize("where", ["missing-dir", "a-directory"])
def test_unwritable_csv_is_one_line_naming_the_flag(tmp_path, capsys, where):
    path = tmp_path / "no" / "x.csv" if where == "missing-dir" else tmp_path
    code = main(["simulate", "--duration", "0.1", "--csv", str(path)])
    assert code == 1
    err = capsys.readouterr().err
    assert err.startswith(f"flexlab simulate: error: --csv {path}: ")
    assert len(err.strip().splitlines()) == 1


def test_demo_prints_both_thesis_designs(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "PD 1.3 / 0.62" in out and "PD 2.9 / 1.4" in out and "iae" in out


def test_dithered_run_reports_the_controller_gains_and_the_dither(capsys):
    argv = ["simulate", "--controller", "pid", "--dither-a", "0.35", "--dither-hz", "11"]
    assert main([*argv, "--duration", "1", "--json"]) == 0
    gains = json.loads(capsys.readouterr().out)["gains"]
    assert gains["ki"] == 1.5
    assert gains["dither"] == {"amplitude_a": 0.35, "frequency_hz": 11.0}


def test_prefilter_flag_filters_the_chosen_channels(capsys):
    """Sec 3.1's experiment: PD 2.9/1.4 with angle and speed through Eq 3-2."""
    argv = ["simulate", "--kp", "2.9", "--kd", "1.4", "--duration", "2", "--json"]
    assert main([*argv, "--prefilter", "angle,speed"]) == 0
    filtered = json.loads(capsys.readouterr().out)
    assert filtered["gains"]["prefilter"] == ["angle", "speed"]
    assert main(argv) == 0
    plain = json.loads(capsys.readouterr().out)
    assert filtered["iae"] != plain["iae"]
    with pytest.raises(SystemExit):
        main([*argv, "--prefilter", "tip"])
    assert "--prefilter" in capsys.readouterr().err
