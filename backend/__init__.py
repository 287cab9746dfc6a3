"""flexlab backend: the web application, its storage and the pure numerical packages."""

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def shipped_dir(name: str) -> Path:
    """The project folder `name` (`frontend`, `migrations`): inside this package where a wheel
    installed it (setup.py), else beside the package in the source checkout."""
    installed = _PACKAGE_DIR / name
    return installed if installed.is_dir() else _PACKAGE_DIR.parent / name
