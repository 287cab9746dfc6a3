"""Queries on whole runs: closing those a crash left running, deleting."""

from sqlalchemy.engine import Engine
from sqlmodel import Session, col, delete, update

from backend.storage.models import Run, RunStatus

RESTART_REASON = "interrupted: flexlab restarted"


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
