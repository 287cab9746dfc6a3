"""Controller presets: named gain sets."""

from fastapi import APIRouter, Response, status
from sqlmodel import col, select

from backend.app.controllers import checked_gains
from backend.app.deps import OperatorDep, RowId, SessionDep
from backend.app.errors import Conflict, NotFound
from backend.storage.errors import PresetNameTaken
from backend.storage.models import ControllerPreset, PresetCreate, PresetPublic
from backend.storage.presets import create_preset

router = APIRouter(prefix="/api/presets", tags=["presets"])


@router.get("")
def list_presets(session: SessionDep) -> list[PresetPublic]:
    return session.exec(select(ControllerPreset).order_by(col(ControllerPreset.name))).all()


@router.get("/{preset_id}")
def get_preset(preset_id: RowId, session: SessionDep) -> PresetPublic:
    preset = session.get(ControllerPreset, preset_id)
    if preset is None:
        raise NotFound(f"no preset {preset_id}")
    return preset


@router.post("", status_code=status.HTTP_201_CREATED)
def post_preset(preset: PresetCreate, session: SessionDep, _: OperatorDep) -> PresetPublic:
    """Store a gain set (checked like the live controller's); 409 if the name is taken."""
    checked_gains(preset.controller_type, preset.gains, "gains.")
    try:
        return create_preset(session, preset)
    except PresetNameTaken as exc:
        raise Conflict(f"name: a preset named {preset.name!r} exists ({exc})") from None


@router.delete("/{preset_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_preset(preset_id: RowId, session: SessionDep, _: OperatorDep) -> Response:
    preset = session.get(ControllerPreset, preset_id)
    if preset is None:
        raise NotFound(f"no preset {preset_id}")
    session.delete(preset)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
