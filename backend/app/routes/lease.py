"""The control lease: one operator at a time (a closing page releases it with a
`fetch(..., {keepalive: true})` DELETE, which, unlike `navigator.sendBeacon`, sends headers)."""

from fastapi import APIRouter, Response, status
from pydantic import Field

from backend.app.deps import LeaseDep, LeaseIdHeader, OperatorDep
from backend.app.schemas import LeaseGranted, LeaseStatus, RequestBody

router = APIRouter(prefix="/api/lease", tags=["lease"])


class LeaseRequest(RequestBody):
    take_over: bool = False
    """Take the lease from another holder (its next request gets 409 `taken over`)."""
    holder: str | None = Field(default=None, min_length=1, max_length=80)
    """Who takes it, in words (the refusals of the others name it: "taken over by …")."""


@router.get("")
def lease_status(lease: LeaseDep) -> LeaseStatus:
    state = lease.state()
    return LeaseStatus(held=state.held, expires_in_s=state.expires_in_s)


@router.post("")
def acquire(
    lease: LeaseDep,
    _: OperatorDep,
    lease_id: LeaseIdHeader = None,
    request: LeaseRequest | None = None,
) -> LeaseGranted:
    """Take the lease, or renew it with its X-Lease-Id; 409 while another operator holds it,
    unless the body is `{"take_over": true}`."""
    take_over = request is not None and request.take_over
    holder = None if request is None else request.holder
    granted_id, expires_in_s = lease.acquire(lease_id, take_over, holder)
    return LeaseGranted(lease_id=granted_id, expires_in_s=expires_in_s)


@router.delete("", status_code=status.HTTP_204_NO_CONTENT)
def release(lease: LeaseDep, _: OperatorDep, lease_id: LeaseIdHeader = None) -> Response:
    lease.release(lease_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
