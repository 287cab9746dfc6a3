"""The controlled stop before the soft limits (category 1) on the loop core (fake clock), and
once through the real worker process: runs, holds, experiments and the live controller that
would carry the arm past a limit are braked inside it, held still, then cut; references
without room before a limit are refused. Figures go to test-output/limit-stop-figures.json."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, Loop, col, place
from test_worker_process import config, wait_for

from backend.control.braking import BrakingTable
from backend.identification.plans import RampPlan, SquareWavePlan
from backend.simulation.reference import Reference
from backend.worker import (
    Disable,
    Enable,
    HardwareWorker,
    Home,
    SelectController,
    SetReference,
    StartExperiment,
    StartRun,
    StopRun,
)
from backend.worker.ring import FIELD
from hardware.daq import DaqConfig, SimConfig
from hardware.params import PAYLOADS
from hardware.plant import PlantOptions

FIGURES: dict[str, float] = {}
LIMIT_DEG = 180.0
KP11 = SelectController("pd", {"kp": 11.0, "kd": 1.4})
ISSUE_RUN = Reference("step", 120.0)
"""The issue's case: home, then PD kp 11 / kd 1.4, a 120 deg step for 1 s."""
SEEDS = range(10)


@pytest.fixture(autouse=True, scope="module")
def write_figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "limit-stop-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


def loop_for(seed=0, payload_g=0, backend="sim"):
    return Loop(backend, daq_config=DaqConfig(sim=SimConfig(payload_g=payload_g, seed=seed)))


def until_stopped(loop, at, max_ticks=4000):
    """Ticks (and `at` commands) until a controlled stop has ended (or `max_ticks`); the
    samples."""
    chunks = [loop.run(1, at=at)]
    while loop.core.tick < max_ticks:
        chunks.append(loop.run(100, at=at))
        if any(e["event"] == "hold_ended" and e["limit_stop"] for e in loop.events):
            chunks.append(loop.run(100))  # and after it
            break
    return np.concatenate(chunks)


def check_stopped_inside(loop, samples, name):
    """The stop's contract: braked, never past the limit, no E-stop, still, then cut; the
    distance it stopped inside the limit and the bound's slack go to FIGURES."""
    stop = next(e for e in loop.events if e["event"] == "limit_stop")
    end = next(e for e in loop.events if e["event"] == "hold_ended" and e["limit_stop"])
    angle = np.degrees(col(samples, "angle"))
    effort = col(samples, "effort")
    ticks = col(samples, "tick").astype(int)
    assert not loop.core.estopped, loop.core.estop_reason
    low, high = np.degrees(loop.config.angle_limits_rad)
    assert low < angle.min() and angle.max() < high
    assert end["still"] and not loop.core.enabled and not loop.core.holding
    after = ticks > end["tick"]
    assert np.all(effort[after] == 0.0)
    assert np.ptp(angle[after]) < 0.5  # it stays where it stopped
    side = math.copysign(1.0, stop["limit_deg"])
    reached = (side * angle[ticks >= stop["tick"]]).max()
    inside = side * stop["limit_deg"] - reached
    travel = reached - side * stop["angle_deg"]
    FIGURES[f"{name}_inside_deg"] = round(inside, 2)
    FIGURES[f"{name}_travel_deg"] = round(travel, 2)
    FIGURES[f"{name}_bound_deg"] = round(stop["travel_bound_deg"], 2)
    assert travel <= stop["travel_bound_deg"] + 1.0  # the bound held (a degree of noise)
    return stop, inside


@pytest.mark.parametrize("seed", SEEDS)
def test_the_issues_kp11_run_is_braked_inside_the_limit_without_an_estop(seed):
    loop = loop_for(seed)
    run = StartRun(1, ISSUE_RUN, duration_s=1.0, controller=KP11, home_first=True)
    samples = until_stopped(loop, {0: [run]})
    record = loop.recorder.runs[1]
    stop, _ = check_stopped_inside(loop, samples, f"kp11_seed{seed}")
    assert record.status == "stopped" and record.reason == stop["reason"]
    assert record.reason.startswith("soft limit approach: braked at ")
    assert "toward the +180 deg limit" in record.reason
    loop.close()


@pytest.mark.parametrize("seed", SEEDS)
def test_a_run_stopped_at_full_speed_toward_a_limit_is_braked_inside_it(seed):
    """StopRun at full speed: the hold's controller (kp 11 to 170 deg) would carry the arm
    on; the controlled stop ends the hold instead."""
    loop = loop_for(seed)
    place(loop, -150.0)
    speed = 2.5 + 0.2 * seed  # rad/s
    samples = loop.run(1, at={0: [StartRun(1, Reference("step", 170.0), controller=KP11)]})
    while samples[-1, FIELD["speed"]] < speed:
        samples = np.concatenate([samples, loop.run(1)])
    samples = np.concatenate([samples, until_stopped(loop, {loop.core.tick: [StopRun()]})])
    record = loop.recorder.runs[1]
    assert record.status == "stopped" and record.reason == "stop requested"
    stop, _ = check_stopped_inside(loop, samples, f"stoprun_{speed:.1f}rad_s_seed{seed}")
    assert stop["tick"] > record.last_tick  # braked in the hold the stop began
    loop.close()


@pytest.mark.parametrize("seed", SEEDS)
def test_an_open_loop_experiment_driving_toward_a_limit_is_braked_inside_it(seed):
    loop = loop_for(seed)
    place(loop, -90.0 + 10.0 * seed)
    push = RampPlan(peak_a=5.0, rate_a_per_s=2.0, rest_s=0.0)
    samples = until_stopped(loop, {0: [StartExperiment(1, push)]})
    record = loop.recorder.runs[1]
    stop, _ = check_stopped_inside(loop, samples, f"open_loop_seed{seed}")
    assert record.status == "stopped" and record.reason == stop["reason"]
    loop.close()


def scenario(rng, direction):
    """One drive toward the limit on `direction`'s side: a kp 11 run to 175 deg, the live
    controller enabled on that reference, or a run stopped at speed."""
    kind = rng.choice(["run", "live", "stoprun"])
    target = Reference("step", direction * 175.0)
    if kind == "run":
        return kind, {0: [StartRun(1, target, duration_s=2.0, controller=KP11)]}
    if kind == "live":
        return kind, {0: [KP11, SetReference(target), Enable()]}
    stop = int(rng.integers(30, 150))
    return kind, {0: [StartRun(1, target, controller=KP11)], stop: [StopRun()]}


@pytest.mark.parametrize("case", range(16))
def test_the_family_stops_inside_the_limits(case):
    """Seeded: every payload, both directions, random starting angles and drives."""
    rng = np.random.default_rng(1000 + case)
    payload = list(PAYLOADS)[case % 4]
    direction = 1.0 if case % 8 < 4 else -1.0
    loop = loop_for(seed=case, payload_g=payload)
    place(loop, -direction * float(rng.uniform(0.0, 150.0)))
    kind, at = scenario(rng, direction)
    samples = until_stopped(loop, at)
    _, inside = check_stopped_inside(loop, samples, f"family{case}_{kind}_{payload}g")
    FIGURES["family_worst_inside_deg"] = round(
        min(FIGURES.get("family_worst_inside_deg", LIMIT_DEG), inside), 2
    )
    loop.close()


def test_on_the_emulated_card_the_issues_run_is_braked_inside_the_limit():
    loop = loop_for(backend="das1600-emulated")
    run = StartRun(1, ISSUE_RUN, duration_s=1.0, controller=KP11, home_first=True)
    samples = until_stopped(loop, {0: [run]})
    check_stopped_inside(loop, samples, "kp11_das1600_emulated")
    assert loop.recorder.runs[1].status == "stopped"
    loop.close()


def test_the_live_controller_is_braked_and_left_disabled_and_moves_wait_for_the_stop():
    loop = loop_for()
    place(loop, -100.0)
    samples = loop.run(1, at={0: [KP11, SetReference(Reference("step", 170.0)), Enable()]})
    while "limit_stop" not in loop.kinds():
        samples = np.concatenate([samples, loop.run(10)])
    refused = loop.core.tick
    loop.run(2, at={refused: [StartRun(1, Reference("step", 0.0)), Enable(), StopRun()]})
    rejected = [e for e in loop.events if e["event"] == "rejected"]
    assert [e["reason"] for e in rejected] == [
        "a controlled stop before a soft limit is braking the arm: wait for it"
    ] * 3
    samples = np.concatenate([samples, until_stopped(loop, {})])
    check_stopped_inside(loop, samples, "live_enabled")
    assert "disabled" not in loop.kinds() and not loop.core.enabled
    loop.close()


def test_disable_cuts_a_controlled_stop_at_once():
    """The operator's Disable is a category 0 stop: the current is cut at once."""
    loop = loop_for()
    place(loop, -100.0)
    loop.run(1, at={0: [KP11, SetReference(Reference("step", 170.0)), Enable()]})
    while "limit_stop" not in loop.kinds():
        loop.run(1)
    samples = loop.run(3, at={loop.core.tick + 1: [Disable()]})
    assert col(samples, "effort")[0] != 0.0 and np.all(col(samples, "effort")[1:] == 0.0)
    assert not loop.core.holding and not loop.core.estopped
    loop.close()


def test_ordinary_moves_are_not_braked():
    """PD 100 deg steps at every payload, the time-optimal 120 deg move, homing from 170
    deg: no controlled stop."""
    for payload in PAYLOADS:
        loop = loop_for(payload_g=payload)
        loop.run(1000, at={0: [SelectController("pd", PD_GAINS), StartRun(1, Reference())]})
        loop.run(800, at={1000: [SelectController("scheduled", {})]})
        loop.run(700, at={1800: [StartRun(2, Reference("step", 120.0), duration_s=2.0)]})
        assert "limit_stop" not in loop.kinds(), payload
        loop.close()
    loop = loop_for()
    place(loop, 170.0)
    loop.run(2500, at={0: [Home()]})
    assert "homed" in loop.kinds() and "limit_stop" not in loop.kinds()
    loop.close()


@pytest.mark.parametrize(
    "reference, message",
    [
        (Reference("step", 178.0), "target 178.0 deg is within 5 deg of the soft limit +180 deg"),
        (Reference("step", -175.5), "target -175.5 deg is within 5 deg of the soft limit -180"),
        (Reference("step", 190.0), "target 190.0 deg is beyond the soft limit +180 deg"),
        (Reference("sine", 176.0, 2.0), "the sine reference's extreme 176.0 deg is within 5"),
        (Reference("sine", -176.0, 2.0), "the sine reference's extreme 176.0 deg is within 5"),
        (Reference("square", -177.0, 2.0), "the square reference's extreme -177.0 deg is with"),
    ],
)
def test_references_without_room_before_a_limit_are_refused_and_change_nothing(reference, message):
    loop = loop_for()
    loop.run(2, at={0: [SelectController("pd", PD_GAINS)]})
    for command in (StartRun(1, reference), SetReference(reference)):
        with pytest.raises(ValueError, match=message.replace("+", r"\+")):
            loop.send(command)
    loop.run(2)
    assert "run_started" not in loop.kinds() and "reference" not in loop.kinds()
    loop.send(StartRun(1, Reference("step", 175.0)))  # 5 deg of room: accepted
    loop.run(1)
    assert loop.kinds()[-1] == "run_started"
    loop.close()


def test_a_closed_loop_plan_without_room_before_a_limit_is_refused():
    loop = loop_for()
    with pytest.raises(ValueError, match=r"the plan's reference 177.0 deg is within 5 deg"):
        loop.send(StartExperiment(1, SquareWavePlan(amplitude_deg=177.0)))
    loop.close()


def test_the_braking_bound_grows_with_speed_and_acceleration_and_holds_on_the_model():
    """The table is monotone, zero at rest, and above the undisturbed model's own stop."""
    for model in PAYLOADS.values():
        table = BrakingTable(model.rigid, 5.0)
        assert table.travel(0.0, 0.0) == 0.0 and table.travel(-1.0, -5.0) == 0.0
        speeds = [table.travel(v, 0.0) for v in np.linspace(0.0, 15.0, 31)]
        accels = [table.travel(3.0, a) for a in np.linspace(-30.0, 30.0, 31)]
        assert np.all(np.diff(speeds) >= 0.0) and np.all(np.diff(accels) >= 0.0)
        assert table.travel(25.0, 0.0) == math.inf and table.travel(1.0, 50.0) == math.inf


def test_the_real_worker_process_brakes_the_issues_run_inside_the_limit():
    with HardwareWorker(config()) as worker:
        first = worker.write_index
        run_id = worker.start_run(ISSUE_RUN, duration_s=1.0, controller=KP11, home_first=True)
        record = worker.wait_for_run(run_id, timeout_s=30.0)
        wait_for(lambda: not worker.status()["holding"], what="the controlled stop's end")
        wait_for(lambda: not worker.status()["enabled"], what="the current cut")
        status = worker.status()
        angle = np.degrees(worker.read_samples(first).data[:, FIELD["angle"]])
    assert record.status == "stopped" and record.reason.startswith("soft limit approach")
    assert status["estop_reason"] is None and angle.max() < LIMIT_DEG


@pytest.mark.parametrize("payload", list(PAYLOADS))
def test_a_rig_weaker_than_its_model_is_still_braked_inside_the_limit(payload):
    """The amplifier gives 4 A where the worker commands 5 (the bound counts on 70 % of the
    model's b1 at 5 A): the live kp 11 controller toward 175 deg from -150 deg."""
    weak = PlantOptions(current_limit_a=4.0)
    loop = Loop(daq_config=DaqConfig(sim=SimConfig(payload_g=payload, plant_options=weak)))
    place(loop, -150.0)
    samples = until_stopped(loop, {0: [KP11, SetReference(Reference("step", 175.0)), Enable()]})
    check_stopped_inside(loop, samples, f"weak_rig_4a_{payload}g")
    loop.close()


def test_homing_toward_a_near_limit_is_braked_inside_it_and_fails_with_the_reason():
    """Limits -3 ... 20 deg, the arm at 19 deg: homing's approach to 0 deg could carry it
    within 2 deg of the lower limit."""
    loop = Loop(angle_limits_rad=(math.radians(-3.0), 0.35))
    place(loop, 19.0)
    samples = until_stopped(loop, {0: [Home()]})
    failed = next(e for e in loop.events if e["event"] == "home_failed")
    stop, _ = check_stopped_inside(loop, samples, "homing_near_limit")
    assert failed["reason"] == stop["reason"] and "toward the -3 deg limit" in stop["reason"]
    assert np.degrees(col(samples, "angle")).min() > -3.0
    loop.close()
