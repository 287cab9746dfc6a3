"""SQLModel tables and their API families: runs, gain changes, signal chunks, presets.

Families follow FastAPI's full-stack template: `XBase` holds the fields a client sends,
`XCreate` is the request body, `XPublic` the response, `X(table=True)` the row.
"""

import enum
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from pydantic import ConfigDict, model_validator
from sqlmodel import JSON, Field, Relationship, SQLModel

from backend.control.names import NO_SHAPER
from backend.storage.verdict import Verdict, honest_metrics, judge

SQLModel.metadata.naming_convention = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}
"""Named constraints, so that Alembic's batch mode can rebuild SQLite tables."""


class UTCDateTime(sa.TypeDecorator[datetime]):
    """A timezone-aware UTC timestamp on every backend (SQLite stores it naive)."""

    impl = sa.DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is not None and value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: pass a timezone-aware one")
        return value.astimezone(UTC) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def utc_now() -> datetime:
    return datetime.now(UTC)


class RunStatus(enum.StrEnum):
    running = "running"
    completed = "completed"
    stopped = "stopped"
    aborted = "aborted"


class LoopTiming(SQLModel):
    """The real-time loop's timing over a run (lateness None for a run of no tick); the
    worker's further figures are kept as extra fields."""

    model_config = ConfigDict(extra="allow")

    lateness_p50_ms: float | None = None
    lateness_p99_ms: float | None = None
    lateness_max_ms: float | None = None
    overruns: int = 0
    ticks: int


class RunBase(SQLModel):
    label: str | None = Field(default=None, max_length=200, index=True)
    tags: list[str] = Field(default_factory=list, sa_type=JSON)
    backend: str = Field(max_length=40, description="DAQ backend: sim, das1600-emulated, das1600")
    payload_g: int | None = Field(default=None, description="Tip payload [g], if known")
    plant_model: str | None = Field(
        default=None,
        max_length=200,
        description="The simulated plant's model (e.g. thesis:380); null on the real rig",
    )
    controller_type: str = Field(max_length=40, index=True)
    gains: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    reference: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)
    home_first: bool = Field(
        default=False,
        sa_column_kwargs={"server_default": sa.false()},
        description="The arm was homed to 0 deg before the run's first sample",
    )
    forced: bool = Field(
        default=False,
        sa_column_kwargs={"server_default": sa.false()},
        description="Started with force: true although its controller was predicted unstable",
    )


class RunCreate(RunBase):
    pass


class Run(RunBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    status: RunStatus = Field(
        default=RunStatus.running,
        sa_type=sa.Enum(RunStatus, native_enum=False, length=16),
        index=True,
    )
    reason: str | None = Field(default=None, description="Why the run stopped or aborted")
    start_angle_deg: float | None = Field(
        default=None, description="The angle of the run's first sample [deg]"
    )
    started_at: datetime = Field(default_factory=utc_now, sa_type=UTCDateTime)
    ended_at: datetime | None = Field(default=None, sa_type=UTCDateTime)
    metrics: dict[str, float | bool | None] | None = Field(default=None, sa_type=JSON)
    timing: dict[str, float | int | None] | None = Field(default=None, sa_type=JSON)
    twin: dict[str, Any] | None = Field(
        default=None,
        sa_type=JSON,
        description="The digital twin beside the run: its model and every mismatch it flagged",
    )
    gain_changes: list["RunGainChange"] = Relationship(
        cascade_delete=True,
        passive_deletes=True,
        sa_relationship_kwargs={"order_by": "RunGainChange.tick"},
    )


def with_shaper(gains: dict[str, Any]) -> dict[str, Any]:
    """Gains as they ran: a run stored without a shaper (older runs) or with null ran none."""
    return {**gains, "shaper": gains.get("shaper") or NO_SHAPER}


class GainChangePublic(SQLModel):
    tick: int
    controller_type: str
    gains: dict[str, Any]

    @model_validator(mode="after")
    def _as_ran(self) -> "GainChangePublic":
        self.gains = with_shaper(self.gains)
        return self


class RunGainChange(SQLModel, table=True):
    """The controller and gains in force from `tick` on (ticks from the run's first sample)."""

    __tablename__ = "run_gain_change"

    id: int | None = Field(default=None, primary_key=True)
    run_id: int = Field(foreign_key="run.id", ondelete="CASCADE", index=True)
    tick: int
    controller_type: str = Field(max_length=40)
    gains: dict[str, Any] = Field(sa_type=JSON)


class RunPublic(RunBase):
    id: int
    status: RunStatus
    reason: str | None
    start_angle_deg: float | None
    started_at: datetime
    ended_at: datetime | None
    metrics: dict[str, float | bool | None] | None
    timing: LoopTiming | None
    twin: dict[str, Any] | None = None
    gain_changes: list[GainChangePublic] = []
    verdict: Verdict | None = Field(
        default=None, description="ok, missed or failed (see API.md); null while running"
    )
    findings: list[str] = Field(default_factory=list, description="One sentence per finding")

    @model_validator(mode="after")
    def _judged(self) -> "RunPublic":
        """Read-time: the shaper as it ran, no settling time that did not exist, the verdict."""
        self.gains = with_shaper(self.gains)
        self.metrics = honest_metrics(self.status, self.metrics)
        self.verdict, self.findings = judge(
            self.status, self.reason, self.reference, self.metrics, self.forced
        )
        return self


class RunSignalChunk(SQLModel, table=True):
    """Consecutive samples of one channel: zlib-compressed little-endian float32 bytes.

    Chunk `seq` of every channel of a run holds the same samples; a flush writes one
    chunk per channel in one transaction.
    """

    __tablename__ = "run_signal_chunk"

    run_id: int = Field(foreign_key="run.id", ondelete="CASCADE", primary_key=True)
    channel: str = Field(max_length=40, primary_key=True)
    seq: int = Field(primary_key=True)
    data: bytes = Field(sa_type=sa.LargeBinary)


class PresetBase(SQLModel):
    name: str = Field(max_length=100, unique=True)
    controller_type: str = Field(max_length=40)
    gains: dict[str, Any] = Field(default_factory=dict, sa_type=JSON)


class PresetCreate(PresetBase):
    pass


class PresetPublic(PresetBase):
    id: int


class ControllerPreset(PresetBase, table=True):
    __tablename__ = "controller_preset"

    id: int | None = Field(default=None, primary_key=True)
