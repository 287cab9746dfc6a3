"""The models the API offers: the thesis's four payloads and the identified ones.

An identified model is assembled per payload label from its newest usable identifications
(completed, or rejected by the quality gate and accepted by an operator): G_1 from a rigid
one (the friction-compensated fit when there is one), G_2 / G_3 from a strain or multisine
one, the Coulomb currents from a friction one. A part no identification gave comes from
the thesis model of the same payload (0 g if the payload is unknown); every part's
`source` says where it came from (the friction's: "identified" or "thesis default").
Ids: `thesis:<g>` and `identified:<payload label>`; and `commissioned:<id>`, the model a
completed commissioning assembled and stored, kept as it was then.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sqlmodel import Session

from backend.app.errors import InvalidInput
from backend.storage.commissionings import completed_commissionings
from backend.storage.identifications import Identification, usable_by_label
from hardware.params import FRICTION, PAYLOADS, Friction, Mode, PayloadModel, RigidBody

THESIS_PREFIX = "thesis:"
IDENTIFIED_PREFIX = "identified:"
COMMISSIONED_PREFIX = "commissioned:"
DEFAULT_MODEL = "thesis:0"
FRICTION_IDENTIFIED = "identified"
FRICTION_THESIS = "thesis default"


@dataclasses.dataclass(frozen=True)
class PlantModel:
    id: str
    source: str
    """thesis or identified."""
    label: str
    payload_g: int | None
    model: PayloadModel
    friction: Friction
    identifications: dict[str, int]
    """The identification each part came from: rigid, strain, friction."""

    def public(self) -> dict[str, Any]:
        r = self.model.rigid
        return {
            "id": self.id,
            "source": self.source,
            "label": self.label,
            "payload_g": self.payload_g,
            "rigid": {"b1": r.b1, "a2": r.a2, "a3": r.a3, "source": r.source},
            "base_modes": [_mode(m) for m in self.model.base_modes],
            "second_modes": [_mode(m) for m in self.model.second_modes],
            "friction": {
                "breakaway_a": self.friction.breakaway_a,
                "kinetic_a": self.friction.kinetic_a,
                "viscous_a_per_rad_s": self.friction.viscous_a_per_rad_s,
                "source": FRICTION_IDENTIFIED
                if "friction" in self.identifications
                else FRICTION_THESIS,
            },
            "identifications": self.identifications,
        }


def _mode(m: Mode) -> dict[str, Any]:
    return {
        "frequency_hz": m.frequency_hz,
        "gain": m.gain,
        "damping": m.damping,
        "source": m.source,
    }


def thesis_models() -> list[PlantModel]:
    return [
        PlantModel(f"{THESIS_PREFIX}{g}", "thesis", f"{g} g (thesis)", g, m, FRICTION, {})
        for g, m in PAYLOADS.items()
    ]


def model_from_parameters(
    model_id: str,
    source: str,
    label: str,
    payload_g: int | None,
    rigid: dict[str, Any] | None = None,
    strain: dict[str, Any] | None = None,
    friction: dict[str, Any] | None = None,
    identifications: dict[str, int] | None = None,
    sources: dict[str, str] | None = None,
) -> PlantModel:
    """A model of identified parts: each of `rigid`, `strain` (also a multisine's) and
    `friction` is an analysis's "parameters" (`backend.app.tasks.analyse_identification`);
    a part not given comes from the thesis model of `payload_g` (0 g if unknown), the
    thesis friction. `sources`: the source text of each given part (default "identified");
    `identifications`: the identification each part came from."""
    sources = sources or {}
    base = PAYLOADS.get(payload_g, PAYLOADS[0])
    rigid_body, base_modes, second_modes = base.rigid, base.base_modes, base.second_modes
    coulomb = FRICTION
    if rigid is not None:
        fit = rigid.get("friction_compensated") or rigid["second_order"]
        rigid_body = RigidBody(fit["b1"], fit["a2"], fit["a3"], sources.get("rigid", "identified"))
    if strain is not None:
        text = sources.get("strain", "identified")
        base_modes = tuple(
            Mode(m["frequency_hz"], m["gain"], m["damping"], text) for m in strain["base_modes"]
        )
        second_modes = tuple(
            Mode(m["frequency_hz"], m["gain"], m["damping"], text) for m in strain["second_modes"]
        )
    if friction is not None:
        breakaway, kinetic = friction["breakaway_a"], friction["kinetic_a"]
        coulomb = Friction(max(breakaway, kinetic), kinetic, FRICTION.viscous_a_per_rad_s)
    model = PayloadModel(payload_g or 0, rigid_body, base_modes, second_modes)
    return PlantModel(
        model_id, source, label, payload_g, model, coulomb, dict(identifications or {})
    )


def assemble(label: str, rows: list[Identification]) -> PlantModel:
    """The identified model of one payload label from its usable identifications
    (newest first)."""
    payload_g = next((r.payload_g for r in rows if r.payload_g is not None), None)
    parts: dict[str, dict[str, Any]] = {}
    used: dict[str, int] = {}
    for row in rows:
        part = "strain" if row.kind in ("strain", "multisine") else str(row.kind)
        if part not in used and part in ("rigid", "strain", "friction"):
            parts[part] = row.parameters or {}
            used[part] = row.id
    return model_from_parameters(
        f"{IDENTIFIED_PREFIX}{label}",
        "identified",
        label,
        payload_g,
        identifications=used,
        sources={part: f"identification {i}" for part, i in used.items()},
        **parts,
    )


def identified_models(session: Session) -> list[PlantModel]:
    return [assemble(label, rows) for label, rows in usable_by_label(session).items()]


def model_from_public(public: dict[str, Any]) -> PlantModel:
    """The PlantModel of its `public()` form (a stored snapshot)."""
    r, f = public["rigid"], public["friction"]

    def modes(key: str) -> tuple[Mode, ...]:
        return tuple(
            Mode(m["frequency_hz"], m["gain"], m["damping"], m.get("source", ""))
            for m in public[key]
        )

    payload_g = public.get("payload_g")
    return PlantModel(
        public["id"],
        public["source"],
        public["label"],
        payload_g,
        PayloadModel(
            payload_g or 0,
            RigidBody(r["b1"], r["a2"], r["a3"], r.get("source", "")),
            modes("base_modes"),
            modes("second_modes"),
        ),
        Friction(f["breakaway_a"], f["kinetic_a"], f["viscous_a_per_rad_s"]),
        dict(public.get("identifications") or {}),
    )


def commissioned_models(session: Session) -> list[PlantModel]:
    """The models of the completed commissionings, newest first."""
    return [model_from_public(row.model) for row in completed_commissionings(session)]


def all_models(session: Session) -> list[PlantModel]:
    return thesis_models() + identified_models(session) + commissioned_models(session)


def resolve(session: Session, model_id: str, field: str = "model") -> PlantModel:
    """The model `model_id`; InvalidInput naming `field` if there is none."""
    if model_id.startswith(THESIS_PREFIX):
        for m in thesis_models():
            if m.id == model_id:
                return m
    elif model_id.startswith(IDENTIFIED_PREFIX):
        label = model_id[len(IDENTIFIED_PREFIX) :]
        rows = usable_by_label(session).get(label)
        if rows:
            return assemble(label, rows)
    elif model_id.startswith(COMMISSIONED_PREFIX):
        for m in commissioned_models(session):
            if m.id == model_id:
                return m
    known = ", ".join(m.id for m in all_models(session))
    raise InvalidInput(field, f"unknown model {model_id!r} (known: {known})")


def current_model(session: Session, plant_id: str | None, payload_g: int | None) -> PlantModel:
    """The model the lab's loop is judged on (pre-flight, planned travel): the simulated
    plant's (`plant_id`); on the rig (None) the newest identified model of its payload,
    else the thesis's (0 g if the payload is unknown)."""
    if plant_id is not None:
        return resolve(session, plant_id)
    same = [m for m in identified_models(session) if m.payload_g == payload_g]
    if same:
        return max(same, key=lambda m: max(m.identifications.values()))
    thesis = {m.payload_g: m for m in thesis_models()}
    return thesis.get(payload_g, thesis[0])


def default_twin_model(session: Session, payload_g: int | None) -> PlantModel:
    """The digital twin's model when none was chosen: the newest completed commissioning's
    (a commissioning is of the rig as it stands), else the newest identified model of the
    payload, else the thesis's (0 g if the payload is unknown)."""
    commissioned = commissioned_models(session)
    if commissioned:
        return commissioned[0]
    return current_model(session, None, payload_g)
