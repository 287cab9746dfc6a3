"""The lab as the routes see it: the hardware worker, the stored runs and the lease.

Every method blocks briefly (commands are confirmed by the worker's events, a run by its
first tick): call them from sync routes, which FastAPI runs in its thread pool.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.engine import Engine
from sqlmodel import Session

from backend.app.auth import ControlLease
from backend.app.controllers import checked_gains, full_gains
from backend.app.errors import Conflict, GatewayTimeout, InvalidInput, Unavailable
from backend.app.persister import RunPersister, TrackedRun
from backend.app.plant_models import PlantModel, current_model, default_twin_model, resolve
from backend.app.preflight import Verdict, preflight
from backend.app.schemas import ControllerSpec, ControllerState, RunRequest, reference_public
from backend.control.homing import HOME_TIMEOUT_S
from backend.control.twin import TwinDesign, design_twin
from backend.storage.models import RunCreate
from backend.storage.recorder import RunRecorder as StoredRun
from backend.worker import (
    EStop,
    HardwareWorker,
    ResetEStop,
    RunRecord,
    SelectController,
    StopRun,
    UpdateGains,
)
from backend.worker.ring import FIELD

log = logging.getLogger(__name__)

CONFIRM_TIMEOUT_S = 2.0
"""How long a command may take to show in the worker's state (it applies within a tick)."""
POLL_S = 0.005
INITIAL_CONTROLLER = ControllerSpec(type="pd")
TWIN_CONFIRM_TIMEOUT_S = 10.0
"""How long a twin change may take to show: the worker builds the twin off the tick (ms,
seconds if its compiled kernel must be built again)."""
STATUS_TIMING_KEYS = ("lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "overruns", "ticks")


class Lab:
    def __init__(
        self,
        worker: HardwareWorker,
        engine: Engine,
        lease: ControlLease,
        payload_g: int | None,
        simulated: bool,
        home_timeout_s: float = HOME_TIMEOUT_S,
    ) -> None:
        self.worker = worker
        self.engine = engine
        self.lease = lease
        self.payload_g = payload_g
        self.simulated = simulated
        self.home_timeout_s = home_timeout_s
        """How long `POST /api/home` may take (a run's `home_first`: the worker's 15 s)."""
        self.persister = RunPersister(worker)
        self.plant = f"thesis:{payload_g}" if simulated and payload_g is not None else None
        """The simulated plant's model id (PUT /api/plant); None on the real rig."""
        self._command_lock = threading.Lock()
        self._run_lock = threading.Lock()
        self._reserved: tuple[str, str] | None = None
        """(who, thread name): a procedure holding the rig between its steps (`reserve`)."""
        self._default_twin: threading.Thread | None = None

    def start(self) -> None:
        """Store runs, select the initial controller, and design the start-up twin in a
        thread (`set_default_twin`: a second of CPU the app does not wait for to serve)."""
        self.persister.start()
        self.select_controller(INITIAL_CONTROLLER)
        self._default_twin = threading.Thread(
            target=self.set_default_twin, name="default-twin", daemon=True
        )
        self._default_twin.start()

    def shutdown(self) -> None:
        """Abort an active run at once (E-stop, current cut: stored `aborted`, reason
        `server shut down`), store what arrived, stop the worker (outputs zeroed)."""
        if self._default_twin is not None:  # it sends a command: before the worker stops
            self._default_twin.join()
        active = self.persister.active()
        if active is not None and self.worker.status()["alive"]:
            self.worker.command(EStop("server shut down"))
            active.done.wait(CONFIRM_TIMEOUT_S + 2 * self.persister.poll_s)
        self.persister.stop()
        self.worker.stop()

    # -- reading -----------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        state = self.worker.status()
        active = self.persister.active()
        lease = self.lease.state()
        return {
            "backend": state["backend"],
            "worker_alive": state["alive"],
            "estop": state["estop"],
            "estop_reason": state["estop_reason"],
            "enabled": state["enabled"],
            "controller": None
            if state["controller"] is None
            else {"type": state["controller"], "gains": state["gains"], "K": state["K"]},
            "reference": reference_public(state["reference"]),
            "active_run": None
            if active is None
            else {"id": active.run_id, "label": active.label, "duration_s": active.duration_s},
            "experiment": _experiment_progress(active, state.get("experiment")),
            "plant": self.plant,
            "speed": state["speed"],
            "timing_events": state["timing_events"],
            "timing": {key: state["timing"].get(key) for key in STATUS_TIMING_KEYS},
            "lease": {"held": lease.held, "expires_in_s": lease.expires_in_s},
            "samples_written": state["samples_written"],
            "worker_death": state["worker_death"],
            "last_stall": state["last_stall"],
            "worker_restarts": state["worker_restarts"],  # the worker replaced after a death
            "homing": state["homing"],
            "holding": state["holding"],
            "recovery": state["recovery"],
            "twin": state["twin"],
        }

    def controller(self) -> ControllerState | None:
        state = self.worker.status()
        if state["controller"] is None:
            return None
        return ControllerState(type=state["controller"], gains=state["gains"])

    # -- control -----------------------------------------------------------------------------

    def select_controller(
        self, spec: ControllerSpec, field_prefix: str = "", force: bool | None = None
    ) -> ControllerState:
        """Select the controller with its gains (defaults for the missing ones), live.
        `force` False/True: pre-flight it first, refusing a predicted-unstable one unless
        True; None (the app's own selections): no pre-flight."""
        gains = full_gains(spec.type, spec.gains, field_prefix)
        if force is not None:
            self.check_preflight(spec.type, gains, force)
        with self._command_lock:
            self._send(SelectController(spec.type, gains))
            return self._confirm_controller(spec.type, gains)

    def update_gains(self, gains: dict[str, Any], force: bool = False) -> ControllerState:
        """Change some gains of the live controller; the others keep their values.
        Pre-flighted: Conflict for a predicted-unstable result unless `force`."""
        with self._command_lock:
            current = self.controller()
            if current is None:
                raise Conflict("no controller selected: PUT /api/controller first")
            checked_gains(current.type, gains)
            merged = {**current.gains, **gains}
            self.check_preflight(current.type, merged, force)
            self._send(UpdateGains(gains))
            return self._confirm_controller(current.type, merged)

    # -- digital twin ------------------------------------------------------------------------

    def twin(self) -> dict[str, Any] | None:
        """The digital twin's status (the worker's `twin`): None without one."""
        return self.worker.status()["twin"]

    def set_twin(self, model_id: str) -> dict[str, Any]:
        """Run the twin of the stored or thesis model `model_id` beside the loop (kept across
        plant switches and worker restarts); InvalidInput naming `model` for an unknown one.
        The design takes ~1-2 s of compute: call it off the event loop."""
        with Session(self.engine) as session:
            model = resolve(session, model_id)
        return self._install_twin(model)

    def set_twin_model(self, model: PlantModel) -> dict[str, Any]:
        """The twin of `model` itself (a commissioning's, before it is offered by id)."""
        return self._install_twin(model)

    def set_default_twin(self) -> dict[str, Any] | None:
        """The start-up twin: `default_twin_model` of the lab's payload, unless a twin was
        set while it was designed (a model the twin cannot be designed for is logged, and
        the lab runs without one)."""
        with Session(self.engine) as session:
            model = default_twin_model(session, self.payload_g)
        try:
            return self._install_twin(model, unless_set=True)
        except (InvalidInput, Unavailable) as exc:
            log.error("no digital twin at start-up (model %s): %s", model.id, exc)
            return None

    def _install_twin(self, model: PlantModel, unless_set: bool = False) -> dict[str, Any]:
        try:
            design = twin_design(model, self.worker.config.period_s)
        except ValueError as exc:
            raise InvalidInput("model", f"no twin for {model.id}: {exc}") from None
        with self._command_lock:
            if unless_set and (twin := self.twin()) is not None:
                return twin
            self._send_twin(design)
            state = self._await(
                lambda s: (s["twin"] or {}).get("model") == model.id,
                "the twin change",
                TWIN_CONFIRM_TIMEOUT_S,
            )
        return state["twin"]

    def _send_twin(self, design: TwinDesign) -> None:
        try:
            self.worker.set_twin(design)
        except RuntimeError as exc:
            raise Unavailable(str(exc)) from None

    # -- pre-flight --------------------------------------------------------------------------

    def analysis_model(self) -> PlantModel:
        """The plant model the pre-flight and the planned travel judge on (`current_model`)."""
        with Session(self.engine) as session:
            return current_model(session, self.plant, self.payload_g)

    def preflight(
        self, controller_type: str, gains: dict[str, Any], margins: bool = True
    ) -> Verdict:
        """The verdict on the controller with its full gains on `analysis_model()`
        (`margins` False: from the closed-loop poles alone when stable)."""
        model = self.analysis_model()
        return preflight(
            controller_type,
            gains,
            model.model,
            model.id,
            design_model=self.worker.config.command_preparer().model,
            dt=self.worker.config.period_s,
            margins=margins,
        )

    def check_preflight(self, controller_type: str, gains: dict[str, Any], force: bool) -> Verdict:
        """The verdict; Conflict with the analysis if predicted unstable and not `force`."""
        verdict = self.preflight(controller_type, gains, margins=False)
        if verdict.refused and not force:
            raise Conflict(verdict.detail, {"analysis": verdict.analysis})
        return verdict

    def reserve(self, who: str, thread_name: str) -> None:
        """Hold the rig for a procedure of several steps (a commissioning): until `release`,
        runs, homing, experiments and plant switches are refused to every thread but
        `thread_name`'s, so no other client's run lands between its steps, and every route
        that could change what the rig does refuses (`deps.refuse_while_reserved`)."""
        self._reserved = (who, thread_name)

    def release(self) -> None:
        self._reserved = None

    def check_reserved(self) -> None:
        """Conflict naming the procedure holding the rig, unless on its own thread."""
        reserved = self._reserved
        if reserved is not None and threading.current_thread().name != reserved[1]:
            raise Conflict(
                f"{reserved[0]} is running and holds the rig: cancel it or wait for it to end"
            )

    def _check_free(self) -> None:
        """Conflict unless the worker is alive, the E-stop clear, no run active and the rig
        not reserved by another thread's procedure."""
        self.check_reserved()
        state = self.worker.status()
        self._check_alive(state)
        if state["estop"]:
            raise Conflict(f"E-stop latched ({state['estop_reason']}): reset it first")
        if state["active_run"] is not None:
            active = self.persister.active()
            shown = "" if active is None else f" {active.run_id}"
            raise Conflict(f"run{shown} is active: stop it or wait for it to end")

    def start_run(self, request: RunRequest) -> int:
        """Start the run on the worker with the requested controller, or the live one
        exactly as it is; store it as it started (the controller and gains of the worker's
        run_started event) and return its id. Pre-flighted (Conflict with the analysis for a
        predicted-unstable controller unless `force`); with `home_first` the worker homes
        the arm first (Conflict if homing fails). Conflict if a run is active or the E-stop
        is latched; InvalidInput if the reference comes within 5 deg of a soft limit."""
        payload_g = self._payload(request.payload_g)
        reference = request.reference.reference()
        refusal = reference.limit_refusal(self.worker.config.angle_limits_rad)
        if refusal is not None:
            raise InvalidInput("reference.amplitude_deg", refusal)
        with self._run_lock:
            self._check_free()
            with self._command_lock:  # no gain change between the pre-flight and the start
                if request.controller is None:
                    live = self.controller()
                    if live is None:
                        raise Conflict("no controller selected: PUT /api/controller first")
                    controller_type, gains, select = live.type, live.gains, None
                else:
                    spec = request.controller
                    controller_type = spec.type
                    gains = full_gains(spec.type, spec.gains, "controller.")
                    select = SelectController(spec.type, gains)
                verdict = self.check_preflight(controller_type, gains, request.force)
                ring_index = self.worker.write_index
                try:
                    worker_run_id = self.worker.start_run(
                        reference,
                        request.duration_s,
                        controller=select,
                        home_first=request.home_first,
                    )
                except RuntimeError as exc:
                    raise Unavailable(str(exc)) from None
            # home_first homes within the worker's HOME_TIMEOUT_S, then starts the run
            timeout_s = CONFIRM_TIMEOUT_S + (HOME_TIMEOUT_S if request.home_first else 0.0)
            record = self._await_run_start(worker_run_id, timeout_s)
            stored = StoredRun(
                self.engine,
                RunCreate(
                    label=request.label,
                    tags=request.tags,
                    backend=self.worker.config.backend,
                    payload_g=payload_g,
                    plant_model=self.plant,
                    controller_type=record.controller,
                    gains=record.gains,
                    reference=request.reference.model_dump(),
                    home_first=request.home_first,
                    forced=verdict.refused,
                ),
                started_at=record.started_at,
            )
            self.persister.track(
                TrackedRun(
                    stored.run_id,
                    worker_run_id,
                    stored,
                    ring_index,
                    request.label,
                    request.duration_s,
                )
            )
            return stored.run_id

    def home(self) -> dict[str, Any]:
        """Bring the arm to 0 deg (the worker's `Home`): `{angle_deg, speed_rad_s,
        elapsed_s}`; Conflict if refused (run active, E-stop latched, busy), GatewayTimeout
        if not home within `home_timeout_s`."""
        with self._run_lock:
            self._check_free()
            try:
                event = self.worker.home(self.home_timeout_s)
            except RuntimeError as exc:
                raise Unavailable(str(exc)) from None
        if event["event"] == "homed":
            return {key: event[key] for key in ("angle_deg", "speed_rad_s", "elapsed_s")}
        reason, elapsed_s = event["reason"], event.get("elapsed_s")
        if elapsed_s is None or elapsed_s >= 0.99 * self.home_timeout_s:  # no report, or timed out
            angle = event.get("angle_deg")
            at = "" if angle is None else f" (at {angle:.1f} deg)"
            raise GatewayTimeout(f"not home within {self.home_timeout_s:g} s: {reason}{at}")
        raise Conflict(f"homing {'refused' if elapsed_s == 0.0 else 'failed'}: {reason}")

    def angle_rad(self) -> float | None:
        """The newest published sample's measured angle (None before the first tick)."""
        batch = self.worker.read_samples(max(self.worker.write_index - 1, 0))
        return float(batch.data[-1, FIELD["angle"]]) if len(batch.data) else None

    def start_experiment(self, plan: Any, run: RunCreate) -> TrackedRun:
        """Start an identification experiment (`plan`, an ExcitationPlan) on the worker as
        the stored run `run`; the tracked run. Conflict if a run is active or the E-stop
        is latched; InvalidInput (field `kind`) if the worker's preparer refuses the plan."""
        with self._run_lock:
            self._check_free()
            ring_index = self.worker.write_index
            try:
                worker_run_id = self.worker.start_experiment(plan)
            except ValueError as exc:
                raise InvalidInput("kind", str(exc)) from None
            except RuntimeError as exc:
                raise Unavailable(str(exc)) from None
            record = self._await_run_start(worker_run_id)
            stored = StoredRun(
                self.engine,
                run.model_copy(update={"plant_model": self.plant}),
                started_at=record.started_at,
            )
            duration_s = plan.n_ticks * self.worker.config.period_s
            tracked = TrackedRun(
                stored.run_id, worker_run_id, stored, ring_index, run.label, duration_s
            )
            self.persister.track(tracked)
            return tracked

    def switch_plant(
        self, plant_id: str, config: Any, payload_g: int | None, follow: Callable[[Any], bool]
    ) -> dict[str, Any]:
        """Restart the simulated worker with `config` (its new plant or speed), the live controller
        selected again; `follow(new_worker)` moves the live stream over and says when it
        has. Conflict on the real rig, during a run or with the E-stop latched."""
        if not self.simulated:
            raise Conflict("the plant is the real rig: only a simulator's plant can be switched")
        with self._run_lock, self._command_lock:
            self.check_reserved()
            state = self.worker.status()
            self._check_alive(state)
            if state["active_run"] is not None or self.persister.active() is not None:
                raise Conflict("a run is active: stop it or wait for it to end")
            if state["estop"]:
                raise Conflict(f"E-stop latched ({state['estop_reason']}): reset it first")
            for run in self.persister.pending():  # an ended run's last samples being stored
                if not run.done.wait(CONFIRM_TIMEOUT_S + 2 * self.persister.poll_s):
                    raise Conflict(f"run {run.run_id} is still being stored: try again")
            current = self.controller()
            old = self.worker
            new = HardwareWorker(config)
            try:
                new.start()
            except Exception as exc:  # the old worker keeps running
                raise Unavailable(f"the worker did not start with the new plant: {exc}") from None
            self.worker = new
            self.persister.worker = new
            self.plant, self.payload_g = plant_id, payload_g
            follow(new)
            old.stop()
        spec = (
            INITIAL_CONTROLLER
            if current is None
            else ControllerSpec(type=current.type, **current.gains)
        )
        self.select_controller(spec)
        return self.status()

    def stop_run(self, run_id: int) -> None:
        """Stop the stored run `run_id` if it executes, and wait until it is stored."""
        run = self.persister.tracked(run_id)
        if run is None:
            raise Conflict(f"run {run_id} is not executing")
        self._send(StopRun())
        run.done.wait(CONFIRM_TIMEOUT_S + 2 * self.persister.poll_s)

    async def estop(self, reason: str) -> dict[str, Any]:
        """Latch the E-stop, from the event loop: the command goes to the worker first (no
        thread of the pool, no lock another request holds), then the wait for its latch."""
        try:
            self.worker.estop(reason)
        except RuntimeError as exc:
            raise Unavailable(str(exc)) from None
        deadline = time.monotonic() + CONFIRM_TIMEOUT_S
        while self._settled(_estop_latched, "the E-stop to latch", deadline) is None:
            await asyncio.sleep(POLL_S)
        return self.status()

    def reset_estop(self) -> dict[str, Any]:
        before = self.worker.status().get("last_rejection")
        self._send(ResetEStop())

        def settled(state: dict[str, Any]) -> bool:
            return not state["estop"] or state.get("last_rejection") is not before

        state = self._await(settled, "the E-stop reset")
        if state["estop"]:
            raise Conflict(f"the E-stop did not reset: {state['last_rejection']['reason']}")
        return self.status()

    # -- helpers -----------------------------------------------------------------------------

    def _payload(self, payload_g: int | None) -> int | None:
        if not self.simulated or payload_g is None:
            return payload_g if payload_g is not None else self.payload_g
        if payload_g != self.payload_g:
            mass = "" if self.payload_g is None else f" ({self.payload_g} g)"
            raise InvalidInput(
                "payload_g",
                f"the simulated plant is {self.plant}{mass}, not {payload_g} g: choose the"
                " plant first (PUT /api/plant)",
            )
        return payload_g

    def _send(self, command: Any) -> None:
        try:
            self.worker.command(command)
        except RuntimeError as exc:
            raise Unavailable(str(exc)) from None

    def _check_alive(self, state: dict[str, Any]) -> None:
        if not state["alive"]:
            raise Unavailable(f"the hardware worker is not running: {state['worker_death']}")

    def _await(
        self,
        predicate: Callable[[dict[str, Any]], bool],
        what: str,
        timeout_s: float = CONFIRM_TIMEOUT_S,
    ) -> dict[str, Any]:
        """The worker's state once `predicate` holds (bounded poll of a real process)."""
        deadline = time.monotonic() + timeout_s
        while (state := self._settled(predicate, what, deadline)) is None:
            time.sleep(POLL_S)
        return state

    def _settled(
        self, predicate: Callable[[dict[str, Any]], bool], what: str, deadline: float
    ) -> dict[str, Any] | None:
        """The worker's state if `predicate` holds, None to poll again; Unavailable if the
        worker is dead or `deadline` passed."""
        state = self.worker.status()
        if predicate(state):
            return state
        self._check_alive(state)
        if time.monotonic() > deadline:
            raise Unavailable(f"the hardware worker did not confirm {what} in time")
        return None

    def _confirm_controller(self, controller_type: str, gains: dict[str, Any]) -> ControllerState:
        self._await(
            lambda s: s["controller"] == controller_type and s["gains"] == gains,
            "the controller change",
        )
        return ControllerState(type=controller_type, gains=gains)

    def _await_run_start(
        self, worker_run_id: int, timeout_s: float = CONFIRM_TIMEOUT_S
    ) -> RunRecord:
        """The worker's record of the run once it started; Conflict if refused."""

        def started_or_rejected(state: dict[str, Any]) -> bool:
            rejection = state.get("last_rejection") or {}
            return (
                self.worker.run(worker_run_id) is not None
                or rejection.get("run_id") == worker_run_id
            )

        state = self._await(started_or_rejected, "the run's start", timeout_s)
        record = self.worker.run(worker_run_id)
        if record is None:
            raise Conflict(f"the worker refused the run: {state['last_rejection']['reason']}")
        return record


def _estop_latched(state: dict[str, Any]) -> bool:
    return state["estop_reason"] is not None


def twin_design(model: PlantModel, period_s: float) -> TwinDesign:
    """The twin of a plant model at the loop's period (its levels in normal operation
    measured on the simulated model: ~1 s, cached per model)."""
    return design_twin(model.id, model.model, model.friction, period_s)


def _experiment_progress(active: TrackedRun | None, progress: dict | None) -> dict | None:
    """The active identification experiment's progress as the API shows it."""
    if active is None or progress is None or progress["run_id"] != active.worker_run_id:
        return None
    return {
        "identification_id": active.identification_id,
        "run_id": active.run_id,
        "fraction": progress["fraction"],
        "elapsed_s": progress["elapsed_s"],
        "eta_s": progress["eta_s"],
    }
