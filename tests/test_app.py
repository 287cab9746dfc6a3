"""Settings, the operator token, `flexlab serve` flags and the deployment files."""

import pytest
import yaml
from pydantic import ValidationError

from backend.app.auth import ControlLease, load_or_create_token
from backend.app.errors import Conflict
from backend.app.settings import Settings
from backend.cli import main
from hardware.daq import SimConfig
from hardware.daq.sim import build_plant


def test_settings_from_the_environment(monkeypatch):
    assert Settings().model_dump(include={"host", "port", "hardware"}) == {
        "host": "127.0.0.1",
        "port": 8000,
        "hardware": "sim",
    }
    assert Settings().database_url == "sqlite:///data/flexlab.db"  # in FLEXLAB_DATA_DIR
    monkeypatch.setenv("FLEXLAB_DAS1600_BASE_ADDRESS", "0x310")
    monkeypatch.setenv("FLEXLAB_CALIBRATION", '{"angle_v_per_rad": 3.0}')
    monkeypatch.setenv("FLEXLAB_HARDWARE", "das1600-emulated")
    monkeypatch.setenv("FLEXLAB_OPERATOR_TOKEN", "")
    settings = Settings()
    config = settings.worker_config()
    assert config.backend == "das1600-emulated" and config.daq.das1600.base_address == 0x310
    assert config.daq.calibration.angle_v_per_rad == 3.0 and settings.operator_token is None


@pytest.mark.parametrize("value", ["rigid", "lubricated", None])
def test_the_gear_model_setting_reaches_the_simulated_plant(monkeypatch, value):
    """FLEXLAB_SIM_GEAR_MODEL: the app simulator's gear model, lubricated
    (the gear film, hardware.plant A6) unless set."""
    if value is not None:
        monkeypatch.setenv("FLEXLAB_SIM_GEAR_MODEL", value)
    daq = Settings().daq_config()
    plant = build_plant(daq.sim, daq.calibration)
    assert plant.options[0].gear_model == (value or "lubricated")
    assert plant.options[0].calibration == daq.calibration


def test_a_bad_sim_gear_model_is_refused_by_name():
    with pytest.raises(ValueError, match=r"sim\.gear_model must be one of lubricated, rigid"):
        SimConfig(gear_model="compliant")


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("FLEXLAB_HARDWARE", "labjack"),
        ("FLEXLAB_PORT", "0"),
        ("FLEXLAB_DAS1600_BASE_ADDRESS", "0x305"),
        ("FLEXLAB_CALIBRATION", '{"angle_v_per_rad": 0}'),
        ("FLEXLAB_SIM_PAYLOAD_G", "100"),
        ("FLEXLAB_SIM_GEAR_MODEL", "compliant"),
    ],
)
def test_bad_settings_name_the_variable(monkeypatch, capsys, name, value):
    monkeypatch.setenv(name, value)
    with pytest.raises(ValidationError):
        Settings()
    assert main(["serve"]) == 1
    assert name in capsys.readouterr().err


def test_serve_flags_are_checked(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--port", "70000"])
    assert exit_info.value.code == 2 and "--port" in capsys.readouterr().err


def test_the_token_is_generated_once_stored_and_printed_once(tmp_path, capsys):
    token = load_or_create_token(None, tmp_path)
    assert token in capsys.readouterr().out and len(token) >= 24
    assert (tmp_path / "operator-token").stat().st_mode & 0o077 == 0
    assert load_or_create_token(None, tmp_path) == token
    assert capsys.readouterr().out == ""
    assert load_or_create_token("configured-token", tmp_path) == "configured-token"


def test_the_lease_expires_after_its_last_use():
    now = [0.0]
    lease = ControlLease(ttl_s=60.0, clock=lambda: now[0])
    lease_id, _ = lease.acquire(None)
    now[0] = 50.0
    lease.check(lease_id)
    now[0] = 100.0
    with pytest.raises(Conflict):
        lease.check(None)
    now[0] = 111.0
    lease.check(None)
    assert lease.state().held is False and lease.acquire(None)[0] != lease_id


def test_compose_file_app_volume_healthcheck_and_postgres_profile():
    with open("docker-compose.yml") as file:
        compose = yaml.safe_load(file)
    app, postgres = compose["services"]["app"], compose["services"]["postgres"]
    assert app["build"] == "." and "flexlab-data:/data" in app["volumes"]
    assert "/api/health" in " ".join(app["healthcheck"]["test"])
    assert postgres["profiles"] == ["postgres"] and "profiles" not in app
    assert set(compose["volumes"]) == {"flexlab-data", "flexlab-postgres"}
    with open("Dockerfile") as file:
        dockerfile = file.read()
    assert 'CMD ["flexlab", "serve"]' in dockerfile and "HEALTHCHECK" in dockerfile
