"""Settings from `FLEXLAB_*` environment variables (pydantic-settings), validated at start."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from backend.identification.gate import DEFAULT_MIN_FIT_PERCENT
from backend.simulation.executor import check_address
from backend.storage.database import DATABASE_FILE
from backend.worker import WorkerConfig
from backend.worker.config import SimSpeed, sim_speed
from hardware.daq import DaqConfig, Das1600Config, SimConfig
from hardware.daq.config import ChannelMap, MotorOutput
from hardware.params import GEAR_MODELS, PAYLOADS
from hardware.sensors import SensorCalibration


def _integer_any_base(value: Any) -> Any:
    """'0x300', '768' or 768 -> 768."""
    return int(value, 0) if isinstance(value, str) else value


REQUIRED_CALIBRATION = (
    "angle_v_per_rad",
    "speed_v_per_rad_s",
    "base_strain_v_per_v",
    "second_strain_v_per_v",
)
"""The gains a real rig's FLEXLAB_CALIBRATION must give (the offsets default to 0 V)."""


class Settings(BaseSettings):
    """Every setting; the environment variable is FLEXLAB_ + the name in capitals."""

    model_config = SettingsConfigDict(env_prefix="FLEXLAB_", extra="ignore", env_ignore_empty=True)
    """An empty variable (e.g. `FLEXLAB_CALIBRATION=`) means the default, like an unset one."""

    database_url: str = ""
    """Empty: the SQLite file flexlab.db in `data_dir`."""
    hardware: Literal["sim", "das1600-emulated", "das1600"] = "sim"
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    operator_token: Annotated[str | None, BeforeValidator(lambda v: v or None)] = Field(
        default=None, min_length=8
    )
    data_dir: Path = Path("data")
    """The lab's folder: the SQLite database (unless `database_url` says otherwise) and the
    stored operator token."""
    das1600_base_address: Annotated[int, BeforeValidator(_integer_any_base)] = 0x300
    das1600_model: Literal["1601", "1602"] = "1602"
    das1600_channels: dict[str, int] = Field(default_factory=dict, validate_default=True)
    """The A/D input of each sensor (`ChannelMap`: angle, speed, base_strain, second_strain)."""
    das1600_dac_range_v: tuple[float, float] = (0.0, 10.0)
    """The D/A jumper range (`Das1600Config.dac_range_v`)."""
    motor: dict[str, Any] = Field(default_factory=dict, validate_default=True)
    """Amps to command volts and the direction signal (`MotorOutput` fields)."""
    calibration: dict[str, float] = Field(default_factory=dict, validate_default=True)
    """Required on `das1600` (at least the four gains); the simulated rigs default it."""
    sim_payload_g: int = 0
    sim_seed: int = 0
    sim_gear_model: str = GEAR_MODELS[0]
    """The simulator's gear model (`PlantOptions.gear_model`): lubricated (default) or rigid."""
    sim_speed: SimSpeed = 1
    """The simulator's speed (`flexlab serve --sim-speed`): 1 real time, N x real time, or
    "max" (as fast as the CPU allows); the DAS-1600 backends run at 1 only."""
    realtime: bool = True
    worker_cpu: int | None = Field(default=None, ge=0)
    """The CPU the worker's loop thread is pinned to (None: the last one allowed)."""
    watchdog_ms: float = Field(default=30.0, gt=0.0)
    """The worker's stall watchdog: no completed tick for this long trips the safe state;
    a tick not completed this long after its deadline while the motor is driven has the
    backend kill the worker (zeroed, E-stop latched, replaced)."""
    oscillation_watchdog: bool = True
    """The worker's oscillation watchdog (a chattering effort or a saturated strain trips)."""
    run_hold_s: float = Field(default=3.0, ge=0.0, le=60.0)
    """The longest hold at a run's normal end (the run's controller until the arm is still)."""
    home_timeout_s: float = Field(default=15.0, gt=0.0, le=120.0)
    """How long `POST /api/home` may take before a 504 (part runs)."""
    lease_ttl_s: float = Field(default=15.0, gt=0.0)
    max_upload_mb: float = Field(default=20.0, gt=0.0)
    """The largest request body [MB, 10^6 bytes]: a larger one gets 413 before any parsing."""
    """The control lease expires this long after its last use (the page renews it)."""
    worker_spare: bool = True
    """Keep a spare worker process ready, so a restart after a worker death is quick."""
    worker_spare_delay_s: float = Field(default=30.0, ge=0.0, lt=3600.0)
    """How long after a worker is ready the spare starts (its imports then)."""
    dask_scheduler: Annotated[str | None, BeforeValidator(lambda v: v or None)] = None
    """A Dask distributed scheduler's address (e.g. tcp://10.0.0.5:8786): the app's jobs (the
    PD gain surface, the benchmark, design searches) run on that cluster instead of the
    local process pool. Unset: the local pool."""
    identification_min_fit_percent: float = Field(default=DEFAULT_MIN_FIT_PERCENT, ge=0.0, le=100.0)
    """The quality gate's lowest median-point fit of a strain or multisine identification's
    output [%] where the request gives no `min_fit_percent`."""

    @field_validator("calibration")
    @classmethod
    def _known_calibration_fields(
        cls, value: dict[str, float], info: ValidationInfo
    ) -> dict[str, float]:
        _built(SensorCalibration, value)
        missing = [name for name in REQUIRED_CALIBRATION if name not in value]
        if info.data.get("hardware") == "das1600" and missing:
            raise ValueError(
                "the das1600 hardware needs the rig's calibration, not the simulator's"
                f" defaults: missing {', '.join(missing)} (JSON, e.g."
                f' {{"angle_v_per_rad": 2.0, ...}}; offsets default to 0 V)'
            )
        return value

    @field_validator("das1600_channels")
    @classmethod
    def _valid_channels(cls, value: dict[str, int]) -> dict[str, int]:
        _built(ChannelMap, value)
        return value

    @field_validator("das1600_dac_range_v")
    @classmethod
    def _valid_dac_range(cls, value: tuple[float, float]) -> tuple[float, float]:
        Das1600Config(dac_range_v=value)
        return value

    @field_validator("motor")
    @classmethod
    def _valid_motor(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        motor = _built(MotorOutput, value)
        dac_range = info.data.get("das1600_dac_range_v")
        if dac_range is not None:  # the motor's volts must fit the D/A range
            DaqConfig(motor=motor, das1600=Das1600Config(dac_range_v=dac_range))
        return value

    @field_validator("sim_payload_g")
    @classmethod
    def _known_payload(cls, value: int) -> int:
        if value not in PAYLOADS:
            raise ValueError(f"must be one of {', '.join(map(str, PAYLOADS))} g")
        return value

    @field_validator("sim_gear_model")
    @classmethod
    def _known_gear_model(cls, value: str) -> str:
        if value not in GEAR_MODELS:
            raise ValueError(f"must be one of {', '.join(GEAR_MODELS)}")
        return value

    @field_validator("sim_speed", mode="before")
    @classmethod
    def _valid_sim_speed(cls, value: Any, info: ValidationInfo) -> SimSpeed:
        try:
            speed = sim_speed(value)
        except ValueError as exc:
            raise ValueError(f"{exc} (FLEXLAB_SIM_SPEED / --sim-speed)") from None
        hardware = info.data.get("hardware")
        if speed != 1 and hardware not in (None, "sim"):
            raise ValueError(
                f"the {hardware} hardware runs in real time only: FLEXLAB_SIM_SPEED /"
                f" --sim-speed must be 1 (the simulator's speed), got {value!r}"
            )
        return speed

    @field_validator("dask_scheduler")
    @classmethod
    def _valid_scheduler(cls, value: str | None) -> str | None:
        if value is not None:
            check_address(value)  # its form only: the cluster may start after the app
        return value

    @field_validator("das1600_base_address")
    @classmethod
    def _valid_base_address(cls, value: int) -> int:
        Das1600Config(base_address=value)
        return value

    @model_validator(mode="after")
    def _database_in_data_dir(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / DATABASE_FILE}"
        return self

    @property
    def simulated(self) -> bool:
        return self.hardware != "das1600"

    @property
    def payload_g(self) -> int | None:
        """The simulated payload; None on the real rig (the operator says what is mounted)."""
        return self.sim_payload_g if self.simulated else None

    def daq_config(self) -> DaqConfig:
        """The DAQ configuration of every backend: the server's and `flexlab loop`'s."""
        return DaqConfig(
            calibration=SensorCalibration(**self.calibration),
            motor=MotorOutput(**self.motor),
            das1600=Das1600Config(
                base_address=self.das1600_base_address,
                model=self.das1600_model,
                channels=ChannelMap(**self.das1600_channels),
                dac_range_v=self.das1600_dac_range_v,
            ),
            sim=SimConfig(
                payload_g=self.sim_payload_g, seed=self.sim_seed, gear_model=self.sim_gear_model
            ),
        )

    def worker_config(self) -> WorkerConfig:
        return WorkerConfig(
            backend=self.hardware,
            daq=self.daq_config(),
            realtime=self.realtime,
            cpu=self.worker_cpu,
            watchdog_s=self.watchdog_ms / 1000.0,
            oscillation_watchdog=self.oscillation_watchdog,
            run_hold_s=self.run_hold_s,
            spare_worker=self.worker_spare,
            spare_delay_s=self.worker_spare_delay_s,
            sim_speed=self.sim_speed,
        )


def _built(kind: type, value: dict[str, Any]) -> Any:
    """The dataclass `kind` from `value`; its own ValueError for a bad value, and one naming
    the known fields for an unknown name."""
    try:
        return kind(**value)
    except TypeError as exc:
        known = ", ".join(f.name for f in dataclasses.fields(kind))
        raise ValueError(f"{exc.args[0].split('() ')[-1]} (known: {known})") from None
