"""The commissioning procedure's Rig on the app's lab: each identification a
stored one (`Identifications.start`, told the payload label only), homing through
`Lab.home`, the verification a stored run (`Lab.start_run`, `home_first`).

Every wait polls the stored rows and the worker's records and wakes at once on a cancel:
the active identification or run is stopped (the worker ends an experiment disabled and a
stopped run's hold restores the state the run found), and the step raises `Cancelled`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from sqlmodel import Session

from backend.app.commissioning.procedure import Cancelled, Identified, Measured, RigFailure
from backend.app.errors import Conflict, GatewayTimeout, InvalidInput, NotFound, Unavailable
from backend.app.identify import DEFAULTS, IdentificationRequest, Identifications
from backend.app.lab import Lab
from backend.app.schemas import ControllerSpec, ReferenceSpec, RunRequest
from backend.simulation.runner import COLUMNS, Signals
from backend.storage.identifications import Identification, IdentificationStatus
from backend.storage.models import Run, RunStatus
from backend.storage.signals import read_signals
from backend.worker.ring import FIELD

POLL_S = 0.1
"""How often a wait looks at the stored row / the worker (a cancel wakes it at once)."""
RUN_STORED_TIMEOUT_S = 10.0
"""How long an ended verification run may take to be stored (the persister's last flush)."""
LAB_ERRORS = (Conflict, GatewayTimeout, InvalidInput, NotFound, Unavailable)
"""What the lab refuses a step with: the step fails with its message."""
RUNNING = (IdentificationStatus.running, IdentificationStatus.analysing)
SHUT_DOWN = "server shut down"
CANCELLED = "cancelled by the operator"


class LabRig:
    """The `Rig` of `backend.app.commissioning.procedure` on the app's lab.

    `overrides`: per identification kind, parameters that replace the procedure's (e.g. a
    test's shorter plans: `{"rigid": {"periods": 2}}`); empty in service."""

    def __init__(
        self,
        lab: Lab,
        identifications: Identifications,
        label: str,
        overrides: dict[str, dict[str, Any]] | None = None,
    ) -> None:
        self.lab = lab
        self.identifications = identifications
        self.dt = lab.worker.config.period_s
        self.label = label
        """The stored runs' label prefix (e.g. `commissioning 3`)."""
        self.overrides = overrides or {}
        self._cancel = threading.Event()
        self._abort: str | None = None
        self._lock = threading.Lock()
        self._identification_id: int | None = None
        self._run_id: int | None = None

    # -- the Rig protocol ------------------------------------------------------------------

    def cancelled(self) -> bool:
        return self._cancel.is_set() and self._abort is None

    def home(self) -> float:
        self._check()
        try:
            homed = self.lab.home()
        except LAB_ERRORS as exc:
            raise RigFailure(f"homing: {exc}") from None
        self._check()
        return float(homed["elapsed_s"])

    def identify(
        self,
        kind: str,
        config: dict[str, Any],
        payload_label: str,
        progress: Callable[[float], None],
    ) -> Identified:
        self._check()
        request = self.request(kind, config, payload_label)
        with self._lock:  # a cancel from now on stops this identification
            try:
                identification_id = self.identifications.start(request)
            except LAB_ERRORS as exc:
                raise RigFailure(f"the {kind} identification did not start: {exc}") from None
            self._identification_id = identification_id
        try:
            row = self._await_identification(identification_id, progress)
        finally:
            with self._lock:
                self._identification_id = None
        if self.cancelled():
            raise Cancelled(
                CANCELLED, float(row.experiment_s or 0.0), identification_id, row.run_id
            )
        self._check()
        status = row.status
        if status == IdentificationStatus.cancelled:  # stopped by someone else
            raise RigFailure(f"identification {identification_id} was cancelled: {row.error}")
        return Identified(
            kind=kind,
            status=status.value,
            parameters=row.parameters,
            rejection_reasons=list(row.rejection_reasons or []),
            goodness=row.goodness,
            error=row.error,
            identification_id=identification_id,
            run_id=row.run_id,
            rig_time_s=float(row.experiment_s or 0.0),
        )

    def verify(
        self,
        controller: str,
        gains: dict[str, Any],
        step_deg: float,
        duration_s: float,
        progress: Callable[[float], None],
    ) -> Measured:
        self._check()
        request = RunRequest.model_validate(
            {
                "controller": ControllerSpec(type=controller, **gains),
                "home_first": True,
                "reference": ReferenceSpec(type="step", amplitude_deg=step_deg),
                "duration_s": duration_s,
                "label": f"{self.label} verification",
                "tags": ["commissioning", "verification"],
            },
            strict=False,  # the procedure's numbers (numpy's among them), not a request's JSON
        )
        with self._lock:
            try:
                run_id = self.lab.start_run(request)  # returns once homed and started
            except LAB_ERRORS as exc:
                raise RigFailure(f"the verification run did not start: {exc}") from None
            self._run_id = run_id
        try:
            homing_s, run_ticks = self._await_run(run_id, duration_s, progress)
        finally:
            with self._lock:
                self._run_id = None
        with Session(self.lab.engine) as session:
            run = session.get(Run, run_id)
            assert run is not None
            run_status, reason = run.status, run.reason
            columns = read_signals(session, run_id)
        self._check()
        if run_status != RunStatus.completed:
            raise RigFailure(f"verification run {run_id} {run_status.value}: {reason}")
        n = len(columns["t"])
        if not n:
            raise RigFailure(f"verification run {run_id} stored no samples")
        # The loop's time: one period per tick, as the controller and the prediction count
        # it (the stored t is the deadlines', which skips the deadlines a stalled loop missed).
        t = np.arange(n) * self.dt
        signals = Signals(t, *(np.asarray(columns[c], dtype=float) for c in COLUMNS[1:]))
        return Measured(
            signals=signals,
            run_id=run_id,
            start_angle_rad=float(signals.angle[0]),
            rig_time_s=homing_s + run_ticks * self.dt,
        )

    # -- cancel and shutdown ---------------------------------------------------------------

    def cancel(self) -> None:
        """`cancelled()` from now on; the active identification or run is stopped (zero
        current once the worker ended it) and its wait raises `Cancelled`."""
        self._cancel.set()
        self._stop_active()

    def abort(self, reason: str = SHUT_DOWN) -> None:
        """The server shuts down: every wait ends with `RigFailure(reason)` (the lab's
        shutdown aborts the active run)."""
        self._abort = reason
        self._cancel.set()

    def _stop_active(self) -> None:
        with self._lock:
            identification_id, run_id = self._identification_id, self._run_id
        if identification_id is not None:
            # Conflict: already analysing or ended; its wait sees the cancel.
            with contextlib.suppress(Conflict, NotFound):
                self.identifications.cancel(identification_id)
        if run_id is not None:
            with contextlib.suppress(*LAB_ERRORS):  # already ended
                self.lab.stop_run(run_id)

    def _check(self) -> None:
        if self._abort is not None:
            raise RigFailure(self._abort)
        if self._cancel.is_set():
            raise Cancelled(CANCELLED)

    # -- helpers ---------------------------------------------------------------------------

    def request(self, kind: str, config: dict[str, Any], payload_label: str) -> Any:
        """The identification request of the procedure's `config` (the kind's DEFAULTS
        with its choices, its quality gate threshold included): every parameter the kind
        has, NO payload_g."""
        values = {**config, **self.overrides.get(kind, {})}
        params = {
            name: values[name]
            for name in DEFAULTS[kind]
            if name in values and values[name] is not None
        }
        if values.get("delay_samples") is not None:
            params["delay_samples"] = values["delay_samples"]
        return IdentificationRequest.model_validate(
            {"kind": kind, "payload_label": payload_label, **params}, strict=False
        )

    def _await_identification(
        self, identification_id: int, progress: Callable[[float], None]
    ) -> Identification:
        """The row once its status is final; `progress` fed from it meanwhile."""
        shown = -1.0
        while True:
            with Session(self.lab.engine) as session:
                row = session.get(Identification, identification_id)
                assert row is not None
                session.expunge(row)
            if row.status not in RUNNING:
                return row
            if self._abort is not None:
                raise RigFailure(self._abort)
            if row.progress != shown:
                shown = float(row.progress)
                progress(shown)
            if self._cancel.wait(POLL_S) and self._abort is None:
                self._stop_active()  # a cancel that raced the start: stop it again

    def _await_run(
        self, run_id: int, duration_s: float, progress: Callable[[float], None]
    ) -> tuple[float, int]:
        """Until the run is stored: (the homing before it [s], its ticks)."""
        tracked = self.lab.persister.tracked(run_id)
        if tracked is None:  # already ended and stored
            return 0.0, round(duration_s / self.dt) + 1
        worker = self.lab.worker
        record = worker.run(tracked.worker_run_id)
        before = worker.read_samples(tracked.ring_index)
        homing_ticks = 0
        if record is not None and len(before.data):
            homing_ticks = max(int(record.first_tick - before.column("tick")[0]), 0)
        deadline_ticks = round(duration_s / self.dt)
        while not tracked.done.wait(POLL_S):
            if self._abort is not None:
                raise RigFailure(self._abort)
            if self._cancel.is_set():
                self._stop_active()
                tracked.done.wait(RUN_STORED_TIMEOUT_S)
                ran_s = (homing_ticks + self._ticks(tracked)) * self.dt
                raise Cancelled(CANCELLED, ran_s, run_id=run_id)
            newest = worker.read_samples(max(worker.write_index - 1, 0))
            if record is not None and len(newest.data):
                done = (newest.data[-1, FIELD["tick"]] - record.first_tick) / deadline_ticks
                progress(float(min(max(done, 0.0), 1.0)))
        return homing_ticks * self.dt, self._ticks(tracked)

    def _ticks(self, tracked: Any) -> int:
        """The ticks the worker recorded of a tracked run (0 before it ended)."""
        record = self.lab.worker.run(tracked.worker_run_id)
        return 0 if record is None or record.samples is None else len(record.samples)
