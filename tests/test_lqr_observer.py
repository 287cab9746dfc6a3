"""The LQR's two observers (Sec 4.1 backward differences, and the steady-state Kalman
observer beyond the thesis), chosen by name in the registry and the CLI, compared in
closed loop on the model the LQR is designed for."""

import dataclasses
import json

import numpy as np
import pytest

from backend.cli import main
from backend.control.registry import build_controller
from backend.design.frequency import analyse_loop
from backend.design.pd_gains import LINEAR
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.params import payload_model
from hardware.plant import Plant

FIRST_MODES = dataclasses.replace(
    payload_model(0),
    base_modes=payload_model(0).base_modes[:1],
    second_modes=payload_model(0).second_modes[:1],
)
"""Eq 4-3's plant: the rigid body and the first mode of each gauge."""


def step_response(observer):
    controller = build_controller("lqr", {"observer": observer})
    plant = Plant(FIRST_MODES, options=LINEAR)
    return controller, simulate(plant, controller, Reference("step", 60.0), 6.0)


def test_the_kalman_observer_closes_a_stable_loop_that_tracks_like_the_thesis_observer():
    """Both observers: stable on the design model, the 60 deg step within 2 % from 5 s on
    (measured 1.5 % at 5 s, 0.5 % at 6 s, both), and the two angle responses within 0.005 rad
    of each other throughout (measured 0.001 rad)."""
    runs = {name: step_response(name) for name in ("difference", "kalman")}
    for name, (controller, result) in runs.items():
        assert controller.observer == name
        assert analyse_loop(controller, FIRST_MODES).stable, name
        late = result.t > 5.0
        assert np.all(np.abs(result.angle[late] - result.reference[late]) < 0.02 * np.radians(60))
    difference, kalman = (runs[name][1].angle for name in ("difference", "kalman"))
    assert np.max(np.abs(kalman - difference)) < 0.005


def test_an_unknown_observer_names_the_gain():
    with pytest.raises(ValueError, match="gain observer must be one of difference, kalman"):
        build_controller("lqr", {"observer": "luenberger"})
    with pytest.raises(ValueError, match="gain observer does not apply to controller pd"):
        build_controller("pd", {"observer": "kalman"})


def test_simulate_takes_the_observer_flag(capsys):
    code = main(
        ["simulate", "--controller", "lqr", "--observer", "kalman", "--duration", "1", "--json"]
    )
    assert code == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "lqr"
    with pytest.raises(SystemExit) as bad:
        main(["simulate", "--controller", "lqr", "--observer", "luenberger"])
    assert bad.value.code == 2
