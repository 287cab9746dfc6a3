"""Controller presets: named gain sets, names unique."""

from sqlalchemy.exc import IntegrityError
from sqlmodel import Session

from backend.storage.errors import PresetNameTaken
from backend.storage.models import ControllerPreset, PresetCreate


def create_preset(session: Session, preset: PresetCreate) -> ControllerPreset:
    """Store a preset; raises PresetNameTaken if its name is in use."""
    row = ControllerPreset.model_validate(preset)
    session.add(row)
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise PresetNameTaken(preset.name) from None
    session.refresh(row)
    return row
