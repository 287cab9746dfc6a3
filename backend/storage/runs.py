"""Queries on whole runs: listing with filters, closing those a crash left running, deleting."""

import sqlalchemy as sa
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.engine import Engine
from sqlmodel import Session, col, delete, func, select, update

from backend.storage.models import Run, RunStatus

RESTART_REASON = "interrupted: flexlab restarted"


def has_tag(tag: str, dialect_name: str) -> sa.ColumnElement[bool]:
    """`tag` is one of the run's tags (an element of the JSON list, matched exactly)."""
    if dialect_name == "postgresql":
        return sa.cast(Run.tags, JSONB).contains([tag])
    elements = func.json_each(Run.tags).table_valued("value")
    return sa.exists(sa.select(1).select_from(elements).where(elements.c.value == tag))


def list_runs(
    session: Session,
    *,
    label: str | None = None,
    tag: str | None = None,
    controller_type: str | None = None,
    status: RunStatus | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Run], int]:
    """One page of the runs that match every filter given, newest first, and how many match.

    `label` matches a substring (any case), `tag` one tag exactly, `controller_type` and
    `status` exactly.
    """
    conditions = []
    if label is not None:
        conditions.append(col(Run.label).icontains(label, autoescape=True))
    if tag is not None:
        conditions.append(has_tag(tag, session.get_bind().dialect.name))
    if controller_type is not None:
        conditions.append(col(Run.controller_type) == controller_type)
    if status is not None:
        conditions.append(col(Run.status) == status)
    total = session.exec(select(func.count()).select_from(Run).where(*conditions)).one()
    page = session.exec(
        select(Run)
        .where(*conditions)
        .order_by(col(Run.started_at).desc(), col(Run.id).desc())
        .offset(offset)
        .limit(limit)
    ).all()
    return list(page), total


def mark_unfinished_runs_aborted(engine: Engine, reason: str = RESTART_REASON) -> list[int]:
    """Mark every `running` run aborted with `reason`; return their ids (call at start-up).

    Their end time stays unknown (None); their signals hold what was flushed.
    """
    with Session(engine) as session:
        ids = (
            session.exec(
                update(Run)
                .where(col(Run.status) == RunStatus.running)
                .values(status=RunStatus.aborted, reason=reason)
                .returning(col(Run.id))
            )
            .scalars()
            .all()
        )
        session.commit()
    return sorted(ids)


def delete_run(session: Session, run_id: int) -> bool:
    """Delete the run with its signals and gain changes; False if there was none."""
    result = session.exec(delete(Run).where(col(Run.id) == run_id))
    session.commit()
    return result.rowcount > 0
