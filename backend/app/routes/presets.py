"""Controller presets: named gain sets."""

from typing import Annotated

from fastapi import APIRouter, Query, Response, status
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


@router.delete("", status_code=status.HTTP_204_NO_CONTENT)
def delete_preset_by_name(
    name: Annotated[str, Query(min_length=1)], session: SessionDep, _: OperatorDep
) -> Response:
    """Delete the preset named `name` (names are unique: what a script knows)."""
    preset = session.exec(select(ControllerPreset).where(ControllerPreset.name == name)).first()
    return _delete(session, preset, f"no preset named {name!r}")


@router.delete("/{preset_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_preset(preset_id: RowId, session: SessionDep, _: OperatorDep) -> Response:
    return _delete(session, session.get(ControllerPreset, preset_id), f"no preset {preset_id}")


def _delete(session: SessionDep, preset: ControllerPreset | None, missing: str) -> Response:
    if preset is None:
        raise NotFound(missing)
    session.delete(preset)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
