"""Request and response bodies of the API that are not storage tables (see API.md)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from backend.control.names import CONTROLLERS
from backend.simulation.reference import Reference
from backend.storage.models import RunPublic

MAX_RUN_DURATION_S = 3600.0
CONTROLLER_TYPES = "one of " + ", ".join(CONTROLLERS)


class RequestBody(BaseModel):
    """A request body: strict types (a number is a JSON number: no `true`, no `"5"`), no
    unknown keys, no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class ControllerSpec(RequestBody):
    """`{"type": "pd", "kp": 2.9, "kd": 1.4}`: the type and any of its gains."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description=CONTROLLER_TYPES)

    @property
    def gains(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class ControllerSelection(ControllerSpec):
    """`PUT /api/controller`: a ControllerSpec; `force` applies a predicted-unstable one."""

    force: bool = Field(default=False, description="Apply it although predicted unstable")


class PreflightRequest(RequestBody):
    """`POST /api/controller/preflight`: a ControllerSpec, or without `type` some gains
    merged with the live controller's (as `PATCH /api/controller/gains`)."""

    model_config = ConfigDict(extra="allow")

    type: str | None = Field(default=None, description=CONTROLLER_TYPES)

    @property
    def gains(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class ReferenceSpec(RequestBody):
    type: Literal["step", "square", "sine"] = "step"
    amplitude_deg: float = Field(default=100.0, ge=-180.0, le=180.0)
    period_s: float | None = Field(default=None, gt=0.0, le=3600.0)

    @model_validator(mode="after")
    def _period_when_periodic(self) -> ReferenceSpec:
        if self.type != "step" and self.period_s is None:
            raise ValueError(f"period_s is required for a {self.type} reference")
        return self

    def reference(self) -> Reference:
        return Reference(self.type, self.amplitude_deg, self.period_s)


class RunRequest(RequestBody):
    controller: ControllerSpec | None = Field(
        default=None, description="Omitted: the live controller exactly as it is"
    )
    home_first: bool = Field(default=False, description="Home the arm to 0 deg first")
    force: bool = Field(default=False, description="Run although predicted unstable")
    reference: ReferenceSpec = Field(default_factory=ReferenceSpec)
    duration_s: float = Field(gt=0.0, le=MAX_RUN_DURATION_S)
    payload_g: int | None = None
    label: str | None = Field(default=None, max_length=200)
    tags: list[str] = Field(default_factory=list, max_length=20)


class ControllerState(BaseModel):
    type: str
    gains: dict[str, Any]


class EStopRequest(RequestBody):
    reason: str = Field(default="operator E-stop", max_length=200)


class LeaseGranted(BaseModel):
    lease_id: str
    expires_in_s: float


class LeaseStatus(BaseModel):
    held: bool
    expires_in_s: float | None


class RunPage(BaseModel):
    items: list[RunPublic]
    total: int
    limit: int
    offset: int


def reference_public(reference: dict[str, Any] | None) -> dict[str, Any] | None:
    """The worker's reference (`kind`, …) as the API shows it (`type`, …)."""
    if reference is None:
        return None
    return {
        "type": reference["kind"],
        "amplitude_deg": reference["amplitude_deg"],
        "period_s": reference["period_s"],
    }
