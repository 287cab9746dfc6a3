"""Dependencies of the routes, as `Annotated` aliases (SessionDep, LabDep, OperatorDep, …)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlmodel import Session

from backend.app.auth import ControlLease, token_matches
from backend.app.lab import Lab
from backend.app.live import LiveFanout

bearer = HTTPBearer(auto_error=False, description="The operator token")


async def get_lab(request: Request) -> Lab:  # async: no thread (the E-stop uses it)
    return request.app.state.lab


def get_session(request: Request) -> Iterator[Session]:
    with Session(request.app.state.lab.engine) as session:
        yield session


def get_fanout(request: Request) -> LiveFanout:
    return request.app.state.fanout


async def require_operator(  # async: no thread of the pool (the E-stop needs it)
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> None:
    """401 unless the request carries `Authorization: Bearer <operator token>`."""
    presented = None if credentials is None else credentials.credentials
    if not token_matches(request.app.state.operator_token, presented):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "Authorization: Bearer <operator token> required"
            if presented is None
            else "the operator token is wrong",
            headers={"WWW-Authenticate": "Bearer"},
        )


def get_lease(request: Request) -> ControlLease:
    return request.app.state.lab.lease


LabDep = Annotated[Lab, Depends(get_lab)]
SessionDep = Annotated[Session, Depends(get_session)]
FanoutDep = Annotated[LiveFanout, Depends(get_fanout)]
LeaseDep = Annotated[ControlLease, Depends(get_lease)]
OperatorDep = Annotated[None, Depends(require_operator)]
LeaseIdHeader = Annotated[str | None, Header(alias="X-Lease-Id")]


def require_lease(_operator: OperatorDep, lease: LeaseDep, lease_id: LeaseIdHeader = None) -> None:
    """409 while another operator holds the control lease (checked after the token)."""
    lease.check(lease_id)


ControlDep = Annotated[None, Depends(require_lease)]
"""Operator token and, if a lease is held, its id: the control routes."""

ROW_ID_MAX = 2**63 - 1
RowId = Annotated[int, Path(ge=1, le=ROW_ID_MAX, description="a stored id (64-bit)")]
"""A run or preset id in a path: beyond a 64-bit integer no row can have it (and the
database driver would fail on it), so it is a 422 like any other bad value."""
