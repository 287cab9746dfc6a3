"""Alembic environment: flexlab's SQLModel metadata and database URL.

The URL is the caller's (`config.attributes["database_url"]`, set by
backend.storage.migrate) or else FLEXLAB_DATABASE_URL (default sqlite:///./data/flexlab.db).
"""

from logging.config import fileConfig

import sqlalchemy as sa
from alembic import context
from sqlmodel import SQLModel

import backend.storage.commissionings
import backend.storage.identifications
import backend.storage.models  # noqa: F401  (defines the tables on SQLModel.metadata)
from backend.storage.database import create_db_engine, database_url_from_env, parse_database_url

config = context.config
if config.config_file_name is not None:
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = SQLModel.metadata


def render_item(type_: str, obj: object, autogen_context) -> str | bool:
    """Write flexlab's and SQLModel's column types as the plain SQLAlchemy types they wrap,
    so that revisions never import application code."""
    if type_ == "type" and isinstance(obj, sa.TypeDecorator):
        return f"sa.{obj.impl!r}"
    return False


def database_url() -> str:
    return config.attributes.get("database_url") or database_url_from_env()


def run_migrations_offline() -> None:
    context.configure(
        url=parse_database_url(database_url()),
        target_metadata=target_metadata,
        literal_binds=True,
        render_item=render_item,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    engine = create_db_engine(database_url())
    try:
        with engine.connect() as connection:
            context.configure(
                connection=connection,
                target_metadata=target_metadata,
                render_as_batch=connection.dialect.name == "sqlite",
                render_item=render_item,
            )
            with context.begin_transaction():
                context.run_migrations()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
