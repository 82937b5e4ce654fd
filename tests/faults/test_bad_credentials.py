"""Bad credentials: a node whose Zenoh login the router refuses fails with that reason, within a
bounded time, instead of hanging (zenoh itself retries a refused login for ever and reports it,
when bounded, as a connection timeout); the ``bad_credentials`` fault makes the launcher start a
node with a wrong password.

References: the router's access control (archytas/bus/acl.py, zenoh usrpwd authentication); the
login budget (archytas.bus.zenoh_bus.LOGIN_BUDGET_S / ARCHYTAS_ZENOH_LOGIN_S)."""

from __future__ import annotations

import time

import pytest

from archytas.app.launcher import NodeFailed, free_port, run
from archytas.bus.zenoh_bus import ENV_LOGIN_S, open_client
from archytas.scenario import Fault
from tests.faults.test_injector_login import acl_bench  # noqa: F401 -- a fixture
from tests.helpers.bench_faults import _scenario

pytestmark = pytest.mark.integration
BUDGET_S = 3.0


@pytest.fixture
def acl_router(acl_bench, monkeypatch):  # noqa: F811 -- the imported fixture
    """test_injector_login's router with the bench's access control, a 3 s login budget."""
    monkeypatch.setenv(ENV_LOGIN_S, str(BUDGET_S))
    ep, _run, creds = acl_bench
    return ep, creds


def test_a_refused_login_fails_within_the_budget_with_its_reason(acl_router):
    ep, creds = acl_router
    # GIVEN a router with the bench's access control; WHEN a node logs in with a wrong password
    t0 = time.monotonic()
    with pytest.raises(ConnectionError) as exc:
        open_client(ep, user="gps_receiver", password="not-the-password")  # noqa: S106
    # THEN it gives up after the login budget (3 s here, + at most one 2 s attempt and the
    # probe) saying the router listens but did not accept the login, naming the user
    assert BUDGET_S <= time.monotonic() - t0 < BUDGET_S + 4.0
    msg = str(exc.value)
    assert "listening but did not accept" in msg and "'gps_receiver'" in msg
    # AND the right password opens at once
    t0 = time.monotonic()
    open_client(ep, user="gps_receiver", password=creds["gps_receiver"]).close()
    assert time.monotonic() - t0 < 2.0


def test_nothing_listening_is_told_apart(monkeypatch):
    # GIVEN no router on the port; WHEN a node opens its session; THEN "nothing listens"
    monkeypatch.setenv(ENV_LOGIN_S, "1")
    with pytest.raises(ConnectionError, match="nothing listens at tcp/127.0.0.1:"):
        open_client(f"tcp/127.0.0.1:{free_port()}", user="gps_receiver", password="x")  # noqa: S106


def test_a_bad_login_budget_is_a_clear_error(monkeypatch):
    monkeypatch.setenv(ENV_LOGIN_S, "soon")
    with pytest.raises(ValueError, match="ARCHYTAS_ZENOH_LOGIN_S='soon' must be seconds"):
        open_client("tcp/127.0.0.1:1", user="u", password="p")  # noqa: S106


@pytest.mark.bench
def test_bench_node_with_bad_credentials_fails_the_run_with_the_reason(tmp_path, monkeypatch):
    # GIVEN the approach with the bad_credentials fault on the rover from the start (access
    # control on, as every `archytas run`), login budget 4 s
    monkeypatch.setenv(ENV_LOGIN_S, "4")
    monkeypatch.delenv("ARCHYTAS_ZENOH_ACL", raising=False)
    scen = _scenario(tmp_path, "badlogin", 20.0,
                     [Fault("gps_receiver", "bad_credentials", 0.0, 0.0, {})])
    # WHEN the bench runs
    t0 = time.monotonic()
    with pytest.raises(NodeFailed) as exc:
        run(str(scen), tmp_path / "run", progress=False, evaluate=False)
    # THEN it fails in well under the launcher's 120 s stall timeout, naming the rover and the
    # refused login; the run folder says it failed
    assert time.monotonic() - t0 < 60.0
    msg = str(exc.value)
    assert "gps_receiver" in msg and "login refused for user 'gps_receiver'" in msg, msg
    assert (tmp_path / "run" / "FAILED").exists()
