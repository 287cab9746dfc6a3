"""The light entry points import none of the heavy modules: python-control (and matplotlib
through it), scipy's signal/optimize/stats, Dask, the web and storage layers; the command
line's parser not even numba or scipy, nor `flexlab serve` as it starts the workers'
forkserver (its imports run beside the app's); the app no analysis library (it loads them in the
background once it serves). Checked by module list in a fresh interpreter each, never by
timing (the start-up times are `python -m bench startup`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

WEB = ("fastapi", "starlette", "uvicorn", "sqlmodel", "sqlalchemy", "alembic", "plotly")
WEB += ("backend.app", "backend.storage")
ANALYSIS = ("control", "matplotlib", "scipy.signal", "scipy.optimize", "scipy.stats", "dask")
ANALYSIS += ("distributed", "backend.design.frequency", "backend.identification.analysis")
COMPILED = ("numba", "llvmlite", "scipy", "backend.control.base", "backend.worker")
"""What only running a command needs: the parser builds no controller and starts no worker."""

PATHS = {
    "flexlab --help": (
        "import contextlib, io\n"
        "from backend.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])",
        WEB + ANALYSIS + COMPILED,
    ),
    "serve starting the workers' forkserver": (
        "from backend.worker.forkserver import start_forkserver, stop_forkserver\n"
        "start_forkserver()\n"
        "stop_forkserver()",
        WEB + ANALYSIS + ("numpy", "numba", "scipy", "backend.control", "backend.worker.core"),
    ),
    "worker start (the forkserver's preload) and every controller": (
        "import backend.worker.preload\n"
        "from backend.control.names import CONTROLLERS\n"
        "from backend.control.registry import build_controller\n"
        "from backend.worker.process import warm_kernels\n"
        "warm_kernels(0.003)\n"
        "for name in CONTROLLERS:\n"
        "    build_controller(name, {'shaper': 'zvd', 'prefilter': ['angle']})",
        WEB + ANALYSIS,
    ),
    "controller base": ("import backend.control.base", WEB + ANALYSIS),
    "the app": (
        "from backend.app.main import create_app\n"
        "from backend.app.settings import Settings\n"
        "create_app(Settings(database_url='sqlite://'))",
        ANALYSIS,
    ),
    "hardware": (
        "import pkgutil, importlib, hardware\n"
        "for m in pkgutil.walk_packages(hardware.__path__, 'hardware.'):\n"
        "    importlib.import_module(m.name)\n"
        "from hardware.daq import open_daq\n"
        "for name in ('sim', 'das1600-emulated'):\n"
        "    open_daq(name).close()",
        ("backend", *WEB, *ANALYSIS),
    ),
}


def modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter holds after running `code` (this checkout first)."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    code += "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.splitlines()[-1]))


def loaded(modules: set[str], names: tuple[str, ...]) -> list[str]:
    """The `names` that are (or have a submodule) in `modules`."""
    return [n for n in names if any(m == n or m.startswith(n + ".") for m in modules)]


@pytest.mark.parametrize("path", PATHS)
def test_light_path_imports_no_heavy_module(path: str) -> None:
    code, heavy = PATHS[path]
    assert loaded(modules_after(code), heavy) == [], f"{path} imports heavy modules"


def test_the_check_sees_a_heavy_import() -> None:
    """A path that imports one is caught: the list check is not vacuous."""
    assert loaded(modules_after("import plotly"), WEB) == ["plotly"]
