"""Commissioning on the simulator: told nothing of the payload, the procedure
finds it - G_R, every mode, the friction - designs a controller that meets the benchmark's
settling target on it, and predicts its verification run; a rejected step or a cancel ends
it with nothing assembled."""

from __future__ import annotations

import math
from typing import Any

import pytest

from backend.app.commissioning.procedure import (
    STEPS,
    Cancelled,
    CommissioningRequest,
    Identified,
    RigFailure,
    run_commissioning,
)
from backend.app.commissioning.simulated_rig import SimulatedRig
from backend.design.time_optimal import time_optimal_move
from backend.simulation.benchmark import SETTLE_RATIO_TARGET
from hardware.params import PAYLOADS
from hardware.plant import PlantOptions

AGREEMENT_DEG = 2.0
"""Predicted vs measured angle RMS of the verification run (the target). At 380 g it
holds because the designed (fixed-model) scheduled move's take-up lasts its full 0.2 s:
with the early exit, a homed motor resting 0.13 deg short of the flank started the measured
move 54 ms after the predicted one (2.3 deg)."""


def _commission(rig: Any, label: str = "a cup") -> tuple[dict, list[tuple]]:
    reports: list[tuple] = []
    result = run_commissioning(
        rig, CommissioningRequest(label), lambda *r: reports.append((r[0], r[1], r[2]))
    )
    return result, reports


@pytest.mark.parametrize("payload_g", [75, 150, 380])
def test_commissioning_finds_the_payload_and_meets_the_targets(payload_g: int) -> None:
    result, reports = _commission(SimulatedRig(payload_g, seed=1))
    assert result["status"] == "completed", result["reason"]
    results, thesis = result["results"], PAYLOADS[payload_g]
    g_r = results["model"]["G_R"]
    for name in ("b1", "a2", "a3"):
        assert g_r[name] == pytest.approx(getattr(thesis.rigid, name), rel=0.05), name
    for key in ("base_modes", "second_modes"):
        found = results["model"][key]
        assert len(found) == len(getattr(thesis, key))
        for mode, truth in zip(found, getattr(thesis, key), strict=True):
            assert mode["frequency_hz"] == pytest.approx(truth.frequency_hz, rel=0.03)
            assert mode["damping"] == pytest.approx(truth.damping, rel=0.25)
    assert results["friction"]["kinetic_a"] == pytest.approx(0.22, abs=0.01)
    assert results["friction"]["breakaway_a"] == pytest.approx(0.32, abs=0.01)
    assert results["payload_estimate_g"] == pytest.approx(payload_g, abs=10.0)
    # The verification run settles within the benchmark's ratio of the thesis G_R's
    # time-optimal move, and the model predicted it.
    optimal = time_optimal_move(thesis, math.radians(100.0)).duration_s
    measured = results["measured"]
    assert measured["settle_1deg_s"] is not None
    assert measured["settle_1deg_s"] <= SETTLE_RATIO_TARGET * optimal
    assert results["agreement"]["angle_rms_deg"] <= AGREEMENT_DEG
    assert len(results["measured"]["signals"]["t"]) <= 1000
    assert result["rig_time_s"] <= 120.0
    assert result["rig_time_s"] == pytest.approx(
        sum(s["rig_time_s"] for s in results["steps"].values())
    )
    assert [s for s in STEPS if results["steps"][s]["status"] == "completed"] == list(STEPS)
    # The payload was never given: the model's is unknown.
    assert result["model"]["payload_g"] is None and result["model"]["source"] == "commissioned"
    # Progress: every step reported, the fraction never falling, ending at 1 with no time left.
    assert {r[0] for r in reports} == set(STEPS)
    fractions = [r[1] for r in reports]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and reports[-1][2] == 0.0


def test_a_step_the_gate_rejects_ends_the_procedure_with_its_reasons() -> None:
    """Rigid gears (the thesis's Eq 2-20 ... 2-23 alone) leave the multisine's beam
    undriven: the strain fit is garbage, the gate rejects it, nothing is assembled."""
    rig = SimulatedRig(0, seed=2, options=PlantOptions(gear_model="rigid"))
    result, reports = _commission(rig)
    assert result["status"] == "failed" and result["step"] == "strain"
    assert result["reason"].startswith("strain rejected by the quality gate: ")
    assert "below the 75 % threshold" in result["reason"]
    assert result["model"] is None and "model" not in result["results"]
    assert "controller" not in result["results"]
    assert result["results"]["steps"]["strain"]["status"] == "rejected"
    assert result["results"]["friction"]["kinetic_a"] > 0.0  # what came before is kept
    assert reports[-1][0] == "strain"


class CancelledInRigid(SimulatedRig):
    """A rig whose operator cancels while Algorithm I runs."""

    def identify(self, kind: str, config: dict, payload_label: str, progress: Any) -> Identified:
        if kind == "rigid":
            raise Cancelled("cancelled by the operator")
        return super().identify(kind, config, payload_label, progress)


class FailsToHome(SimulatedRig):
    def home(self) -> float:
        raise RigFailure("E-stop pressed")


def test_a_cancel_or_a_rig_failure_ends_the_procedure_without_a_model() -> None:
    result, _ = _commission(CancelledInRigid(75, seed=0))
    assert result["status"] == "cancelled" and result["step"] == "rigid"
    assert result["model"] is None and "model" not in result["results"]
    assert result["results"]["steps"]["rigid"]["status"] == "cancelled"
    assert result["results"]["steps"]["friction"]["status"] == "completed"

    result, _ = _commission(FailsToHome(75, seed=0))
    assert result["status"] == "failed" and result["reason"] == "home: E-stop pressed"
    assert result["model"] is None and result["rig_time_s"] == 0.0


def test_bad_requests_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="verify_step_deg"):
        CommissioningRequest("cup", 130.0)
    with pytest.raises(ValueError, match="verify_step_deg"):
        CommissioningRequest("cup", 2.0)
    with pytest.raises(ValueError, match="payload_label"):
        CommissioningRequest("")
    with pytest.raises(ValueError, match="unknown payload 42"):
        SimulatedRig(42)
