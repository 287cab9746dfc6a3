"""setuptools: the packages, and the folders `frontend/` and `migrations/` shipped inside
`backend` (`backend/frontend`, `backend/migrations` in the wheel; `backend.shipped_dir` finds
them there or, in the source checkout, beside the package). The rest is in pyproject.toml."""

from setuptools import find_namespace_packages, find_packages, setup

SHIPPED = {"backend.frontend": "frontend", "backend.migrations": "migrations"}
"""Package in the wheel: the folder it is made of."""


def shipped_packages() -> list[str]:
    """Each shipped folder and its subfolders, as packages of data files."""
    return [
        f"{package}{sub}"
        for package, folder in SHIPPED.items()
        for sub in ["", *(f".{name}" for name in find_namespace_packages(folder))]
        if "__pycache__" not in sub
    ]


setup(
    packages=[*find_packages(include=["backend*", "hardware*"]), *shipped_packages()],
    package_dir=SHIPPED,
    package_data={package: ["*"] for package in shipped_packages()},
)
