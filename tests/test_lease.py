"""The control lease: TTL 15 s, take-over (the old holder is told
`taken over`), E-stop reset by any token holder when no lease is held and by the holder
when one is. Unit tests with an injected clock; API tests against the real app (sim worker)."""

import pytest
from test_api import AUTH, make_client

from backend.app.auth import ControlLease
from backend.app.errors import Conflict
from backend.app.settings import Settings


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock():
    return Clock()


def test_the_lease_expires_ttl_after_its_last_use(clock):
    lease = ControlLease(15.0, clock)
    mine, ttl_s = lease.acquire(None)
    assert ttl_s == 15.0
    clock.now = 10.0
    lease.check(mine)  # a control request renews it: now until 25 s
    clock.now = 24.9
    with pytest.raises(Conflict, match="held by another operator"):
        lease.acquire(None)
    clock.now = 25.0
    assert not lease.state().held
    assert lease.acquire(None)[0] != mine


def test_take_over_hands_the_lease_over_and_tells_the_old_holder(clock):
    lease = ControlLease(15.0, clock)
    old, _ = lease.acquire(None)
    new, _ = lease.acquire(None, take_over=True)
    assert new != old and lease.state().held
    for attempt in (
        lambda: lease.check(old),
        lambda: lease.acquire(old),
        lambda: lease.release(old),
    ):
        with pytest.raises(Conflict, match="taken over"):
            attempt()
    lease.check(new)
    back, _ = lease.acquire(old, take_over=True)  # the old holder takes it back
    with pytest.raises(Conflict, match="taken over"):
        lease.check(new)
    lease.release(back)
    lease.check(new)  # nobody holds it: any token holder may control


def test_take_over_of_a_free_lease_just_takes_it(clock):
    lease = ControlLease(15.0, clock)
    granted, _ = lease.acquire(None, take_over=True)
    lease.check(granted)
    with pytest.raises(Conflict, match="held by another operator"):
        lease.check(None)


def test_the_settings_default_ttl_is_15_s():
    assert Settings().lease_ttl_s == 15.0


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with make_client(tmp_path_factory.mktemp("lease")) as test_client:
        yield test_client


@pytest.fixture
def free(client):
    """The lease free after the test (whoever holds it)."""
    yield
    lease = client.app.state.lab.lease
    lease.release(lease.acquire(None, take_over=True)[0])


def test_a_take_over_answers_the_old_holder_409_taken_over(client, free):
    first = client.post("/api/lease", headers=AUTH).json()
    assert first["expires_in_s"] == 15.0
    refused = client.post("/api/lease", headers=AUTH)
    assert refused.status_code == 409 and '"take_over": true' in refused.json()["detail"]
    taken = client.post("/api/lease", json={"take_over": True}, headers=AUTH)
    assert taken.status_code == 200 and taken.json()["lease_id"] != first["lease_id"]
    old = {**AUTH, "X-Lease-Id": first["lease_id"]}
    stale = client.put("/api/controller", json={"type": "pd"}, headers=old)
    assert stale.status_code == 409 and "taken over" in stale.json()["detail"]
    assert client.post("/api/lease", headers=old).status_code == 409
    new = {**AUTH, "X-Lease-Id": taken.json()["lease_id"]}
    assert client.put("/api/controller", json={"type": "pd"}, headers=new).status_code == 200
    bad = client.post("/api/lease", json={"take_over": "please"}, headers=AUTH)
    assert bad.status_code == 422


def test_reset_by_any_token_holder_without_a_lease_and_by_the_holder_with_one(client, free):
    # A second tab with the same token: E-stop and reset, nobody holding the lease.
    assert client.post("/api/estop", headers=AUTH).json()["estop"]
    reset = client.post("/api/estop/reset", headers=AUTH)
    assert reset.status_code == 200 and not reset.json()["estop"]
    holder = {**AUTH, "X-Lease-Id": client.post("/api/lease", headers=AUTH).json()["lease_id"]}
    assert client.post("/api/estop", headers=AUTH).json()["estop"]  # E-stop: never the lease
    refused = client.post("/api/estop/reset", headers=AUTH)
    assert refused.status_code == 409 and "lease" in refused.json()["detail"]
    assert client.get("/api/status").json()["estop"]  # refused: nothing changed
    assert client.post("/api/estop/reset", headers=holder).status_code == 200


@pytest.mark.parametrize("holder", ["the Design page in another tab", "nightly batch script"])
def test_a_named_holder_is_named_in_the_others_refusals(client, free, holder):
    first = client.post("/api/lease", json={"holder": "the Live page"}, headers=AUTH).json()
    held = client.post("/api/lease", json={"holder": holder}, headers=AUTH)
    assert held.status_code == 409 and "held by the Live page" in held.json()["detail"]
    assert held.json()["lease"]["holder"] == "the Live page"
    assert held.json()["lease"]["taken_over"] is False
    assert 0.0 < held.json()["lease"]["expires_in_s"] <= 15.0
    taken = client.post("/api/lease", json={"take_over": True, "holder": holder}, headers=AUTH)
    assert taken.status_code == 200
    old = {**AUTH, "X-Lease-Id": first["lease_id"]}
    told = client.put("/api/controller", json={"type": "pd"}, headers=old).json()
    assert f"taken over by {holder}" in told["detail"]
    assert told["lease"] == {**told["lease"], "taken_over": True, "holder": holder}
    for bad in ("", "x" * 81, 5):
        refused = client.post("/api/lease", json={"holder": bad}, headers=AUTH)
        assert refused.status_code == 422 and "holder" in refused.text


def test_the_token_check_answers_204_or_401_and_changes_nothing(client):
    before = client.get("/api/status").json()
    assert client.post("/api/token", headers=AUTH).status_code == 204
    for wrong in ({"Authorization": "Bearer not-the-token"}, {}):
        answer = client.post("/api/token", headers=wrong)
        assert answer.status_code == 401 and "token" in answer.json()["detail"]
    after = client.get("/api/status").json()
    assert after["controller"] == before["controller"] and after["lease"] == before["lease"]
