"""Plant models: the thesis's four payloads and those assembled from identifications."""

from typing import Any

from fastapi import APIRouter

from backend.app.deps import SessionDep
from backend.app.plant_models import all_models, resolve

router = APIRouter(prefix="/api/models", tags=["models"])


@router.get("")
def get_models(session: SessionDep) -> list[dict[str, Any]]:
    """`thesis:0|75|150|380` and `identified:<payload label>`, each with G_1, the modes of
    G_2 and G_3, friction, and where each part came from."""
    return [m.public() for m in all_models(session)]


@router.get("/{model_id:path}")
def get_model(model_id: str, session: SessionDep) -> dict[str, Any]:
    from backend.app.errors import InvalidInput, NotFound

    try:
        return resolve(session, model_id).public()
    except InvalidInput as exc:
        raise NotFound(str(exc)) from None
