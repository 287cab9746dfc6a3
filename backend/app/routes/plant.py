"""The simulated plant: which model the simulator runs (a thesis payload or an identified
model), switched by restarting the hardware worker with it."""

import dataclasses
import time
from typing import Any

from fastapi import APIRouter, Request
from pydantic import Field

from backend.app.deps import ControlDep, LabDep, SessionDep
from backend.app.errors import Conflict
from backend.app.plant_models import resolve
from backend.app.schemas import RequestBody
from hardware.daq.sim import sim_plant_options
from hardware.params import PAYLOADS

router = APIRouter(prefix="/api/plant", tags=["plant"])

FOLLOW_TIMEOUT_S = 2.0
"""How long the live stream may take to move to the restarted worker (one frame)."""


class PlantRequest(RequestBody):
    model: str = Field(examples=["thesis:380", "identified:0 g"], max_length=200)


@router.get("")
def get_plant(lab: LabDep, session: SessionDep) -> dict[str, Any]:
    """The simulated plant's model (`model` null on the real rig)."""
    if lab.plant is None:
        return {"model": None, "backend": lab.worker.config.backend}
    return {"model": lab.plant, "backend": lab.worker.config.backend, **_public(session, lab.plant)}


@router.put("")
def put_plant(
    body: PlantRequest, request: Request, lab: LabDep, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Run the simulator on `model`: the worker restarts with it (the live controller kept);
    409 on the real rig, during a run or an identification, or with the E-stop latched."""
    if not lab.simulated:
        raise Conflict("the plant is the real rig: only a simulator's plant can be switched")
    plant = resolve(session, body.model)
    config = lab.worker.config
    sim = config.daq.sim
    payload_g = plant.payload_g if plant.payload_g in PAYLOADS else lab.payload_g
    options = sim_plant_options(sim, config.daq.calibration)
    options = dataclasses.replace(options, friction_params=plant.friction)
    new_sim = dataclasses.replace(
        sim, payload_g=payload_g or 0, model=plant.model, plant_options=options
    )
    new_config = dataclasses.replace(config, daq=dataclasses.replace(config.daq, sim=new_sim))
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
    return {"model": plant.id, "status": status, **_public(session, plant.id)}


def _public(session: SessionDep, model_id: str) -> dict[str, Any]:
    public = resolve(session, model_id).public()
    public.pop("id")
    return public
