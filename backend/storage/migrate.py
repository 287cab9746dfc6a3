"""Apply the Alembic migrations in migrations/ (the app's lifespan calls upgrade_to_head)."""

from alembic import command
from alembic.config import Config

from backend import shipped_dir

MIGRATIONS_DIR = shipped_dir("migrations")


def alembic_config(url: str) -> Config:
    """An Alembic configuration for `url` without alembic.ini (leaves logging alone)."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.attributes["database_url"] = url
    return config


def upgrade_to_head(url: str) -> None:
    """Create or upgrade the schema of the database at `url` to the newest revision."""
    command.upgrade(alembic_config(url), "head")
