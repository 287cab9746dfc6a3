"""The simulated plant: which model the simulator runs (a thesis payload or an identified
model) and at what speed (1 real time, N x, or "max"), switched by restarting the hardware
worker with them."""

import dataclasses
import time
from typing import Any

from fastapi import APIRouter, Request
from pydantic import Field, field_validator, model_validator

from backend.app.deps import ControlDep, LabDep, SessionDep
from backend.app.errors import Conflict
from backend.app.plant_models import resolve
from backend.app.schemas import RequestBody
from backend.worker.config import SimSpeed, sim_speed
from hardware.daq.config import MAX_START_DEG
from hardware.daq.sim import sim_plant_options
from hardware.params import PAYLOADS

router = APIRouter(prefix="/api/plant", tags=["plant"])

FOLLOW_TIMEOUT_S = 2.0
"""How long the live stream may take to move to the restarted worker (one frame)."""


class PlantRequest(RequestBody):
    model: str | None = Field(
        default=None, examples=["thesis:380", "identified:0 g"], max_length=200
    )
    """None: the current plant."""
    speed: SimSpeed | None = Field(default=None, examples=[1, 20, "max"])
    """1 real time, N >= 1 x real time, "max"; None: the current speed."""
    start_deg: float = Field(
        0.0,
        ge=-MAX_START_DEG,
        le=MAX_START_DEG,
        strict=True,
        description="where the simulated arm rests when the new plant starts",
    )

    @field_validator("speed", mode="before")
    @classmethod
    def _valid_speed(cls, value: object) -> SimSpeed | None:
        return None if value is None else sim_speed(value)

    @model_validator(mode="after")
    def _something_to_switch(self) -> "PlantRequest":
        if self.model is None and self.speed is None:
            raise ValueError('give "model", "speed" or both')
        return self


@router.get("")
def get_plant(lab: LabDep, session: SessionDep) -> dict[str, Any]:
    """The simulated plant's model (`model` null on the real rig) and the loop's `speed`."""
    config = lab.worker.config
    here = {"model": lab.plant, "backend": config.backend, "speed": config.sim_speed}
    if lab.plant is None:
        return here
    return {**here, **_public(session, lab.plant)}


@router.put("")
def put_plant(
    body: PlantRequest, request: Request, lab: LabDep, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Run the simulator on `model` at `speed` (either kept when not given), the arm at rest
    at `start_deg`: the worker restarts with them (the live controller kept); 409 on the
    real rig, for a speed other than 1 on a DAS-1600 backend, during a run or an
    identification, or with the E-stop latched."""
    config = lab.worker.config
    speed = config.sim_speed if body.speed is None else body.speed
    if speed != 1 and config.backend != "sim":
        raise Conflict(
            f"the {config.backend} backend runs in real time only: speed must be 1, got {speed!r}"
        )
    if not lab.simulated:
        raise Conflict("the plant is the real rig: only a simulator's plant can be switched")
    plant = resolve(session, body.model or lab.plant)
    sim = config.daq.sim
    payload_g = plant.payload_g if plant.payload_g in PAYLOADS else lab.payload_g
    options = sim_plant_options(sim, config.daq.calibration)
    options = dataclasses.replace(options, friction_params=plant.friction)
    new_sim = dataclasses.replace(
        sim,
        payload_g=payload_g or 0,
        model=plant.model,
        plant_options=options,
        start_deg=body.start_deg,
    )
    new_config = dataclasses.replace(
        config, daq=dataclasses.replace(config.daq, sim=new_sim), sim_speed=speed
    )
    fanout = request.app.state.fanout

    def follow(worker: Any) -> bool:
        fanout.follow(worker)
        deadline = time.monotonic() + FOLLOW_TIMEOUT_S
        while getattr(fanout, "_next_worker", None) is not None:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    status = lab.switch_plant(plant.id, new_config, payload_g, follow)
    return {"model": plant.id, "speed": speed, "status": status, **_public(session, plant.id)}


def _public(session: SessionDep, model_id: str) -> dict[str, Any]:
    public = resolve(session, model_id).public()
    public.pop("id")
    return public
