"""Commissionings as the app runs them: one thread each carries
`run_commissioning` on the lab's rig (`LabRig`) and writes the commissioning row on every
report; a completed one stores its model as `commissioned:<id>` (offered by /api/models),
a failed or cancelled one stores none.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from sqlalchemy.engine import Engine
from sqlmodel import Session

from backend.app.commissioning.lab_rig import CANCELLED, SHUT_DOWN, LabRig
from backend.app.commissioning.procedure import CommissioningRequest, run_commissioning
from backend.app.errors import Conflict, GatewayTimeout, InvalidInput, NotFound, Unavailable
from backend.app.identify import Identifications
from backend.app.lab import Lab
from backend.app.plant_models import COMMISSIONED_PREFIX, PlantModel, model_from_public
from backend.app.tasks import number
from backend.storage.commissionings import (
    Commissioning,
    CommissioningStatus,
    create_commissioning,
    update_commissioning,
)

log = logging.getLogger(__name__)

CANCEL_WAIT_S = 15.0
"""How long a cancel waits for the procedure to end (the active step is stopped at once)."""
IDENTIFICATION_PARTS = ("rigid", "strain", "friction")


class Commissionings:
    """Starts commissionings (one at a time) and carries each to its end on a thread.

    `overrides`: per identification kind, parameters replacing the procedure's (`LabRig`);
    a test's shorter plans, empty in service."""

    def __init__(
        self,
        lab: Lab,
        identifications: Identifications,
        engine: Engine,
        overrides: dict[str, dict[str, Any]] | None = None,
    ) -> None:
        self.lab = lab
        self.identifications = identifications
        self.engine = engine
        self.overrides = overrides or {}
        self._lock = threading.Lock()
        self._active: dict[int, tuple[LabRig, threading.Thread]] = {}

    def active(self) -> int | None:
        """The running commissioning's id, if any."""
        with self._lock:
            return next(iter(self._active), None)

    def start(self, request: CommissioningRequest) -> int:
        """Store the commissioning and start its thread; its id. Conflict while a
        commissioning, a run or an identification is active or the E-stop is latched."""
        with self._lock:
            for other in self._active:
                raise Conflict(f"commissioning {other} is running: cancel it or wait for it")
            self._check_free()
            with Session(self.engine) as session:
                row = create_commissioning(
                    session,
                    Commissioning(
                        payload_label=request.payload_label,
                        verify_step_deg=request.verify_step_deg,
                        step=None,
                    ),
                )
                commissioning_id = row.id
            assert commissioning_id is not None
            rig = LabRig(
                self.lab,
                self.identifications,
                f"commissioning {commissioning_id} ({request.payload_label})",
                self.overrides,
            )
            thread = threading.Thread(
                target=self._run,
                args=(commissioning_id, rig, request),
                name=f"commissioning-{commissioning_id}",
                daemon=True,
            )
            self._active[commissioning_id] = (rig, thread)
            self.lab.reserve(f"commissioning {commissioning_id}", thread.name)
            thread.start()
        return commissioning_id

    def cancel(self, commissioning_id: int) -> None:
        """Stop the commissioning's active step (zero current) and wait for it to end
        `cancelled`; Conflict unless it is running."""
        with self._lock:
            entry = self._active.get(commissioning_id)
        if entry is None:
            with Session(self.engine) as session:
                row = session.get(Commissioning, commissioning_id)
                if row is None:
                    raise NotFound(f"no commissioning {commissioning_id}")
                raise Conflict(
                    f"commissioning {commissioning_id} is {row.status.value}, not running"
                )
        rig, thread = entry
        rig.cancel()
        thread.join(CANCEL_WAIT_S)

    def shutdown(self, timeout_s: float = 5.0) -> None:
        """Every running commissioning ends `failed` (server shut down); join the threads."""
        with self._lock:
            entries = list(self._active.values())
        for rig, _ in entries:
            rig.abort(SHUT_DOWN)
        self.wait_idle(timeout_s)

    def wait_idle(self, timeout_s: float = 5.0) -> None:
        """Join the commissioning threads."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            threads = [thread for _, thread in self._active.values()]
        for thread in threads:
            thread.join(max(deadline - time.monotonic(), 0.0))

    # -- the thread ------------------------------------------------------------------------

    def _check_free(self) -> None:
        state = self.lab.worker.status()
        if not state["alive"]:
            raise Unavailable(f"the hardware worker is not running: {state['worker_death']}")
        if state["estop"]:
            raise Conflict(f"E-stop latched ({state['estop_reason']}): reset it first")
        active = self.lab.persister.active()
        if active is not None and active.identification_id is not None:
            raise Conflict(
                f"identification {active.identification_id} is running: cancel it or wait for it"
            )
        if active is not None or state["active_run"] is not None:
            shown = "" if active is None else f" {active.run_id}"
            raise Conflict(f"run{shown} is active: stop it or wait for it to end")
        if state["homing"]:
            raise Conflict("the arm is homing: wait for it")

    def _run(self, commissioning_id: int, rig: LabRig, request: CommissioningRequest) -> None:
        last = {"step": None}

        def report(step: str, fraction: float, eta_s: float | None, results: dict) -> None:
            last["step"] = step
            plain = jsonable(results)
            self._update(
                commissioning_id,
                step=step,
                progress=float(fraction),
                eta_s=None if eta_s is None else number(eta_s),
                results=plain,
                rig_time_s=steps_rig_time(plain),
            )

        try:
            result = run_commissioning(rig, request, report)
            self._finish(commissioning_id, request, result)
        except Exception as exc:
            log.exception("commissioning %d failed", commissioning_id)
            step = last["step"]
            self._update(
                commissioning_id,
                status=CommissioningStatus.failed,
                model=None,
                reason=f"{step or 'start'}: {type(exc).__name__}: {exc}",
                eta_s=None,
            )
        finally:
            self.lab.release()
            with self._lock:
                self._active.pop(commissioning_id, None)

    def _finish(
        self, commissioning_id: int, request: CommissioningRequest, result: dict[str, Any]
    ) -> None:
        status = CommissioningStatus(result["status"])
        results = jsonable(result.get("results") or {})
        model = None
        if status == CommissioningStatus.completed:
            model = snapshot(commissioning_id, request.payload_label, result["model"], results)
            # Resolvable as stored (KeyError/TypeError: failed); the twin moves to it before
            # the commissioning says completed.
            self._follow_twin(model_from_public(model))
            results["model_id"] = model["id"]
        reason = result.get("reason")
        if status == CommissioningStatus.cancelled and not reason:
            reason = CANCELLED
        with Session(self.engine) as session:
            row = session.get(Commissioning, commissioning_id)
            fraction = 1.0 if status == CommissioningStatus.completed else row.progress
        self._update(
            commissioning_id,
            status=status,
            step=result.get("step"),
            progress=fraction,
            eta_s=None,
            results=results,
            model=model,
            reason=reason,
            rig_time_s=float(result.get("rig_time_s") or steps_rig_time(results)),
        )

    def _follow_twin(self, model: PlantModel) -> None:
        """The digital twin moves to the new commissioned model (its default: the rig as it
        stands now); an operator's choice can be made again with PUT /api/twin."""
        try:
            self.lab.set_twin_model(model)
        except (InvalidInput, Unavailable, Conflict, GatewayTimeout) as exc:
            log.warning("the twin stays on its model, not %s: %s", model.id, exc)

    def _update(self, commissioning_id: int, **values: Any) -> None:
        with Session(self.engine) as session:
            update_commissioning(session, commissioning_id, **values)


def snapshot(
    commissioning_id: int, payload_label: str, model: dict[str, Any], results: dict[str, Any]
) -> dict[str, Any]:
    """The stored model (`PlantModel.public()` form) offered as `commissioned:<id>`: the
    procedure was told no payload, so `payload_g` is None; `identifications` the
    identification each part came from."""
    used = dict(model.get("identifications") or {})
    for part in IDENTIFICATION_PARTS:
        identification_id = (results.get(part) or {}).get("identification_id")
        if identification_id is not None:
            used[part] = identification_id
    return {
        **jsonable(model),
        "id": f"{COMMISSIONED_PREFIX}{commissioning_id}",
        "source": "commissioned",
        "label": payload_label,
        "payload_g": None,
        "identifications": used,
    }


def steps_rig_time(results: dict[str, Any]) -> float:
    """The rig time of the steps so far (each step's `rig_time_s` in `results["steps"]`)."""
    steps = results.get("steps") or {}
    return float(sum((s or {}).get("rig_time_s") or 0.0 for s in steps.values()))


def jsonable(value: Any) -> Any:
    """`value` as JSON the API can send: numpy scalars and arrays as Python numbers and
    lists, tuples as lists, NaN and infinities as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy array or scalar
        return jsonable(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    if isinstance(value, float):
        return number(value)
    return value
