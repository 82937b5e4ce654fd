"""``archytas fault inject`` against a bench whose router has access control on (``archytas up``):
it logs in with the run folder's ``fault_injector`` credentials found through the launcher's
registry, and it never hangs: no router, a refused login, or nobody listening each end in exit 1
within the connect timeout with the reason.

References: the ACL policy (archytas/bus/acl.py: only fault_injector and nav_computer may put fault
commands) and the router's own refusal of a wrong login (zenoh usrpwd authentication)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from archytas.bus import acl
from archytas.contracts import faults as F
from archytas.contracts import keys
from emulators.fault_injector import EXIT_NO_ROUTER, EXIT_OK, cli

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.integration
INJECT = ["inject", "--target", "imu_can", "--type", "spikes", "--connect-timeout", "2"]


def _wait_port(port: int, timeout_s: float = 15.0) -> None:
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"router not listening on {port}")


@pytest.fixture
def acl_bench(tmp_path, monkeypatch):
    """A router with the bench's ACL, its logins in RUN/zenoh, registered as the launcher does."""
    from archytas.app.launcher import free_port

    monkeypatch.setenv(acl.ENV_STATE_DIR, str(tmp_path / "state"))
    for var in ("ARCHYTAS_ZENOH_USER", "ARCHYTAS_ZENOH_PASSWORD", "ARCHYTAS_RUN_DIR",
                "ARCHYTAS_ZENOH"):
        monkeypatch.delenv(var, raising=False)
    run = tmp_path / "run"
    creds = acl.make_credentials()
    acl_path = acl.write_router_acl(run / "zenoh", creds)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(  # noqa: S603 -- our own router module
        [sys.executable, "-m", "archytas.bus.router", "--listen", ep, "--acl", str(acl_path)],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_port(port)
        yield ep, run, creds
    finally:
        router.terminate()
        router.wait(10)


def _subscriber(ep: str, creds: dict[str, str]):
    """gps_receiver's login (it subscribes to fault commands under the ACL)."""
    import zenoh

    from archytas.bus.zenoh_bus import client_config

    s = zenoh.open(client_config(ep, "gps_receiver", creds["gps_receiver"]))
    got, ev = [], threading.Event()
    sub = s.declare_subscriber(keys.FAULT_CMD, lambda x: (got.append(x.payload.to_bytes()),
                                                          ev.set()))
    return s, sub, got, ev


def test_inject_finds_the_login_of_the_registered_bench(acl_bench):
    ep, run, creds = acl_bench
    s, sub, got, ev = _subscriber(ep, creds)
    try:
        # GIVEN the bench registered for its port, and no credentials in the environment
        acl.register_bench(ep, run)
        # WHEN `archytas fault inject --zenoh EP` (nothing else)
        assert cli(INJECT + ["--zenoh", ep]) == EXIT_OK
        # THEN the node receives the command
        assert ev.wait(10)
        assert F.decode_command(got[0]).fault.kind == "spikes"
    finally:
        sub.undeclare()
        s.close()


def test_inject_with_run_dir_flag(acl_bench):
    ep, run, creds = acl_bench
    s, sub, got, ev = _subscriber(ep, creds)
    try:
        assert cli(INJECT + ["--zenoh", ep, "--run-dir", str(run)]) == EXIT_OK
        assert ev.wait(10)
    finally:
        sub.undeclare()
        s.close()


def test_refused_login_fails_fast(acl_bench, capsys):
    ep, run, creds = acl_bench
    # GIVEN no registry entry and no run folder: no login; the router refuses the session
    t0 = time.monotonic()
    assert cli(INJECT + ["--zenoh", ep]) == EXIT_NO_ROUTER
    assert time.monotonic() - t0 < 10
    err = capsys.readouterr().err
    assert "within 2 s" in err and "no login" in err, err


def test_wrong_password_fails_fast(acl_bench, tmp_path, capsys, monkeypatch):
    ep, _, _ = acl_bench
    monkeypatch.setenv("ARCHYTAS_ZENOH_USER", "fault_injector")
    monkeypatch.setenv("ARCHYTAS_ZENOH_PASSWORD", "not-the-password")
    t0 = time.monotonic()
    assert cli(INJECT + ["--zenoh", ep]) == EXIT_NO_ROUTER
    assert time.monotonic() - t0 < 10
    assert "ARCHYTAS_ZENOH_USER" in capsys.readouterr().err


def test_nobody_listening_is_an_error(acl_bench, capsys):
    ep, run, _ = acl_bench
    assert cli(INJECT + ["--zenoh", ep, "--run-dir", str(run)]) == EXIT_NO_ROUTER
    assert "no node subscribed" in capsys.readouterr().err


def test_no_bench_running_fails_within_seconds(tmp_path, monkeypatch, capsys):
    from archytas.app.launcher import free_port

    monkeypatch.setenv(acl.ENV_STATE_DIR, str(tmp_path / "state"))
    monkeypatch.delenv("ARCHYTAS_ZENOH_USER", raising=False)
    ep = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    assert cli(INJECT + ["--zenoh", ep]) == EXIT_NO_ROUTER
    assert time.monotonic() - t0 < 10
    assert "is a bench running" in capsys.readouterr().err


def test_a_dead_launchers_entry_is_ignored(tmp_path, monkeypatch):
    monkeypatch.setenv(acl.ENV_STATE_DIR, str(tmp_path / "state"))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])  # noqa: S603
    dead.wait()
    acl.register_bench("tcp/127.0.0.1:7447", tmp_path, pid=dead.pid)
    assert acl.registered_run_dir("tcp/127.0.0.1:7447") is None
    acl.register_bench("tcp/127.0.0.1:7447", tmp_path)
    assert acl.registered_run_dir("tcp/127.0.0.1:7447") == tmp_path.resolve()
    acl.unregister_bench("tcp/127.0.0.1:7447")
    assert acl.registered_run_dir("tcp/127.0.0.1:7447") is None


def test_run_dir_without_the_login_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ARCHYTAS_ZENOH_USER", raising=False)
    assert cli(INJECT + ["--zenoh", "tcp/127.0.0.1:7447", "--run-dir", str(tmp_path)]) == 2
    assert "no zenoh credentials" in capsys.readouterr().err
