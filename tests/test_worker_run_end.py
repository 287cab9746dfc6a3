"""A run's end on the loop core (fake clock): the hold after a normal end, and a run with
its own controller giving the live one back. Hold times go to test-output/hold-figures.json."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, STEP, Loop, col

from backend.simulation.reference import Reference
from backend.worker import EStop, SelectController, StartRun, StopRun, UpdateGains
from hardware.daq import DaqConfig, SimConfig

FIGURES: dict[str, float] = {}
ISSUE_RUN = StartRun(1, Reference("step", 80.0), duration_s=1.0)
"""A run in a limit cycle: 1 s, PD kp 11 (kd 1.4), 80 deg: the arm at 1.7 rad/s when it
ends. (At 100 deg and more, the controlled stop before the soft limit brakes it first:
tests/test_worker_limit_stop.py.)"""


@pytest.fixture(autouse=True, scope="module")
def write_figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "hold-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


def ended(loop, kind):
    return next(e for e in loop.events if e["event"] == kind)


def test_without_the_hold_the_100_deg_kp11_run_is_braked_inside_the_soft_limit():
    """The scenario that coasted past 180 deg (run_hold_s 0: the current cut at the run's
    end, the thesis's rigid gears): the controlled stop brakes it inside during the run."""
    loop = Loop(run_hold_s=0.0, daq_config=DaqConfig(sim=SimConfig(gear_model="rigid")))
    run = StartRun(1, Reference("step", 100.0), duration_s=1.0)
    samples = loop.run(1000, at={0: [SelectController("pd", {"kp": 11.0, "kd": 1.4}), run]})
    assert loop.recorder.runs[1].reason.startswith("soft limit approach")
    assert np.degrees(col(samples, "angle")).max() < 178.0 and not loop.core.estopped
    loop.close()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_hold_stops_the_issues_run_inside_the_limits_and_the_arm_is_still(backend):
    loop = Loop(backend)
    samples = loop.run(1400, at={0: [SelectController("pd", {"kp": 11.0, "kd": 1.4}), ISSUE_RUN]})
    record = loop.recorder.runs[1]
    assert record.status == "completed" and record.last_tick == 333
    assert ended(loop, "run_ended")["hold"] and not loop.core.estopped
    hold = ended(loop, "hold_ended")
    assert hold["still"] and 0.2 <= hold["hold_s"] <= 3.0
    FIGURES[f"hold_issue_run_kp11_{backend}_s"] = hold["hold_s"]
    angle, speed, effort = (col(samples, k) for k in ("angle", "speed", "effort"))
    assert np.degrees(angle).max() < 180.0
    assert np.all(col(samples, "run_id")[334:] == 0)  # hold ticks are not the run's
    assert np.any(effort[334 : hold["tick"]] != 0.0) and np.all(effort[hold["tick"] + 1 :] == 0.0)
    assert np.max(np.abs(speed[hold["tick"] - 60 : hold["tick"] + 1])) <= 0.05
    assert np.ptp(angle[hold["tick"] + 1 :]) < math.radians(0.5)  # it stays where it stopped
    assert not loop.core.enabled and not loop.core.holding
    loop.close()


def test_a_settled_run_holds_only_until_still_and_stopped_runs_hold_too():
    loop = Loop()
    loop.run(1500, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP, duration_s=4.0)]})
    FIGURES["hold_settled_pd_100deg_4s_s"] = ended(loop, "hold_ended")["hold_s"]
    assert ended(loop, "hold_ended")["hold_s"] < 1.0
    tick = loop.core.tick
    loop.run(1200, at={tick: [StartRun(2, Reference("step", 50.0))], tick + 100: [StopRun()]})
    assert loop.recorder.runs[2].status == "stopped"
    run_end = [e for e in loop.events if e["event"] == "run_ended"][-1]
    hold = [e for e in loop.events if e["event"] == "hold_ended"][-1]
    assert run_end["hold"] and hold["tick"] > run_end["last_tick"] and hold["hold_s"] <= 3.0
    FIGURES["hold_stopped_mid_move_s"] = hold["hold_s"]
    loop.close()


def test_an_estop_cuts_the_current_at_once_without_a_hold():
    loop = Loop()
    samples = loop.run(
        200, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)], 100: [EStop()]}
    )
    assert not ended(loop, "run_ended")["hold"] and "hold_ended" not in loop.kinds()
    assert np.all(col(samples, "effort")[100:] == 0.0)
    loop.close()


def test_a_motion_command_ends_the_hold_first():
    loop = Loop()
    loop.run(
        400,
        at={
            0: [SelectController("pd", {"kp": 11.0, "kd": 1.4}), ISSUE_RUN],
            340: [StartRun(2, Reference("step", 0.0), duration_s=0.5)],
        },
    )
    hold = ended(loop, "hold_ended")
    assert (hold["tick"], hold["still"]) == (340, False)
    assert loop.recorder.runs[2].first_tick == 340
    loop.close()


def test_a_run_with_its_own_controller_gives_the_live_one_back_with_its_gains():
    loop = Loop()
    own = SelectController("pid", {"kp": 4.0, "kd": 1.5, "ki": 1.0})
    loop.run(
        2000,
        at={
            0: [SelectController("pd", PD_GAINS)],
            5: [StartRun(1, Reference("step", 20.0), duration_s=1.0, controller=own)],
            200: [UpdateGains({"kp": 5.0})],  # during the run: to the run's controller
        },
    )
    record = loop.recorder.runs[1]
    assert record.controller == "pid" and record.gains == own.gains
    assert [(c["name"], c["gains"]["kp"]) for c in record.changes] == [("pid", 5.0)]
    restored = [e for e in loop.events if e["event"] == "controller"][-1]
    assert restored["restored"] and restored["tick"] == ended(loop, "hold_ended")["tick"]
    assert (loop.core.controller_name, loop.core.gains) == ("pd", PD_GAINS)
    assert loop.core.controller.gains.kp == 2.9
    # The preparer follows the truth: a later gain change builds on the restored PD.
    loop.core.sync(loop.preparer)
    loop.run(2, at={loop.core.tick: [UpdateGains({"kd": 1.0})]})
    assert loop.core.gains == {"kp": 2.9, "kd": 1.0}
    loop.close()


def test_a_gain_change_prepared_for_a_controller_no_longer_live_changes_nothing():
    """Prepared during the run (for its pid), applied after the run's end restored the pd:
    rejected, naming both, and the pd keeps its gains."""
    loop = Loop(run_hold_s=0.0)
    own = SelectController("pid", {"kp": 4.0})
    loop.run(
        20,
        at={0: [SelectController("pd", PD_GAINS), StartRun(1, Reference("step", 5.0), 0.03, own)]},
    )
    assert loop.core.controller_name == "pd"
    loop.run(2, at={loop.core.tick: [UpdateGains({"ki": 2.0})]})  # the preparer still sees pid
    rejected = loop.events[-1]
    assert rejected["event"] == "rejected" and "live controller is now pd" in rejected["reason"]
    assert loop.core.gains == PD_GAINS
    loop.close()


def test_a_run_without_a_controller_runs_the_live_one_exactly_as_it_is():
    loop = Loop()
    K = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    loop.run(30, at={0: [SelectController("lqr", {"K": K}), StartRun(1, STEP)], 20: [StopRun()]})
    record = loop.recorder.runs[1]
    # As it ran: the K and the observer (the default, model) the LQR was built with.
    assert record.controller == "lqr" and record.gains == {"K": K, "observer": "model"}
    assert tuple(loop.core.controller.gains.K) == tuple(K)
    loop.close()
