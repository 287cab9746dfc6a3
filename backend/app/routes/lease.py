"""The control lease: one operator at a time."""

from fastapi import APIRouter, Response, status

from backend.app.deps import LeaseDep, LeaseIdHeader, OperatorDep
from backend.app.schemas import LeaseGranted, LeaseStatus

router = APIRouter(prefix="/api/lease", tags=["lease"])


@router.get("")
def lease_status(lease: LeaseDep) -> LeaseStatus:
    state = lease.state()
    return LeaseStatus(held=state.held, expires_in_s=state.expires_in_s)


@router.post("")
def acquire(lease: LeaseDep, _: OperatorDep, lease_id: LeaseIdHeader = None) -> LeaseGranted:
    """Take the lease, or renew it with its X-Lease-Id; 409 while another operator holds it."""
    granted_id, expires_in_s = lease.acquire(lease_id)
    return LeaseGranted(lease_id=granted_id, expires_in_s=expires_in_s)


@router.delete("", status_code=status.HTTP_204_NO_CONTENT)
def release(lease: LeaseDep, _: OperatorDep, lease_id: LeaseIdHeader = None) -> Response:
    lease.release(lease_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
