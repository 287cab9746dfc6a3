"""Dependencies of the routes, as `Annotated` aliases (SessionDep, LabDep, OperatorDep, …)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Request, status
from fastapi.requests import HTTPConnection
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlmodel import Session

from backend.app.auth import ControlLease, token_matches
from backend.app.errors import Conflict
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

READING_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
RESERVATION_EXEMPT = frozenset(
    {
        ("POST", "/api/estop"),  # stopping the rig never waits
        ("POST", "/api/commissioning/{commissioning_id}/cancel"),  # the holder's own end
        ("POST", "/api/token"),  # checks the token, changes nothing
        ("POST", "/api/lease"),  # who may send control requests, not what the rig does
        ("DELETE", "/api/lease"),
        ("POST", "/api/controller/preflight"),  # computations on a model
        ("POST", "/api/design/pd-surface"),
        ("POST", "/api/design/lqr"),
        ("POST", "/api/analysis/margins"),
        ("POST", "/api/benchmark"),
        ("POST", "/api/presets"),  # stored gain sets (applying one is PUT /api/controller)
        ("DELETE", "/api/presets"),
        ("DELETE", "/api/presets/{preset_id}"),
        ("POST", "/api/runs/import"),  # a run recorded elsewhere, stored
    }
)
"""The (method, route path) pairs a procedure holding the rig (`Lab.reserve`) lets through:
every other route but a reading one is refused while it holds it (`refuse_while_reserved`).
Not the E-stop's reset: it would let the procedure go on after an operator stopped it (the
E-stop ends a commissioning at its active or next step, which releases the rig)."""


async def refuse_while_reserved(connection: HTTPConnection) -> None:
    """409 naming the procedure holding the rig (a commissioning) for every request but a
    reading one and `RESERVATION_EXEMPT`'s, before the route's own work and its body's
    validation; a request without the operator token gets its 401 first. The app's
    dependency: a new route is refused until it is classified."""
    scope = connection.scope
    if scope["type"] != "http" or scope["method"] in READING_METHODS:
        return
    if (scope["method"], scope["route"].path) in RESERVATION_EXEMPT:
        return
    try:
        connection.app.state.lab.check_reserved()
    except Conflict:
        await require_operator(connection, await bearer(connection))  # 401 before the 409
        raise


ROW_ID_MAX = 2**63 - 1
RowId = Annotated[int, Path(ge=1, le=ROW_ID_MAX, description="a stored id (64-bit)")]
"""A run or preset id in a path: beyond a 64-bit integer no row can have it (and the
database driver would fail on it), so it is a 422 like any other bad value."""
