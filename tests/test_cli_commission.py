"""`flexlab commission`: the simulated commissioning's JSON contract and its refusals."""

from __future__ import annotations

import json

import pytest

from backend.cli import main


def test_commission_simulate_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["commission", "--simulate", "--payload", "150", "--json", "--seed", "3"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "completed", out["reason"]
    assert set(out["model"]["G_R"]) == {"b1", "a2", "a3"}
    assert out["model"]["G_R"]["b1"] == pytest.approx(3.9938, rel=0.05)
    for key, count in (("base_modes", 3), ("second_modes", 2)):
        assert len(out["model"][key]) == count
        assert all(set(m) == {"frequency_hz", "damping", "gain"} for m in out["model"][key])
    assert out["controller"]["type"] == "scheduled"
    assert out["controller"]["preflight"]["verdict"] == "stable"
    for key in ("predicted", "measured"):
        metrics = out["verification"][key]
        assert {"settle_1deg_s", "settle_ratio_to_optimal", "overshoot", "peak_current_a"} <= set(
            metrics
        )
        assert "signals" not in metrics
    assert out["agreement"]["within_target"] is True
    assert 0.0 < out["rig_time_s"] <= 120.0
    assert out["plant_model"]["id"] == "commissioned:offline"
    assert out["plant_model"]["payload_g"] is None


def test_commission_refuses_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["commission", "--simulate", "--payload", "42"])
    assert exit_.value.code == 2
    assert "argument --payload: invalid choice: 42" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["commission", "--simulate", "--verify-step-deg", "200"])
    assert "argument --verify-step-deg: must be within 5..120 deg" in capsys.readouterr().err
    assert main(["commission", "--payload", "150"]) == 2
    assert "commissioning a rig runs in the server: POST /api/commissioning" in (
        capsys.readouterr().err
    )
    assert main(["commission", "--simulate", "--label", ""]) == 1
    assert "payload_label must be a text of 1 to 100 characters" in capsys.readouterr().err
