"""Zenoh, always configured explicitly: multicast scouting off, loopback endpoints, a router.

Every node is a Zenoh *client* of one router (``archytas.bus.router``, a Python process opened in
router mode).  Nothing is discovered: the endpoint is given (``--zenoh tcp/127.0.0.1:7447`` or
``ARCHYTAS_ZENOH``).  Publishers use reliable transport with blocking congestion control so that
nothing is dropped in fast mode; flow is bounded by the lockstep window (contracts.clock).
"""

from __future__ import annotations

import ipaddress
import json
import math
import os
import time

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENV_ENDPOINT = "ARCHYTAS_ZENOH"
RECONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}
# a node's login: attempts of LOGIN_ATTEMPT_S until ARCHYTAS_ZENOH_LOGIN_S (compose starts services
# in any order, the router may come seconds later); then a clear error, never a silent hang
ENV_LOGIN_S = "ARCHYTAS_ZENOH_LOGIN_S"
LOGIN_BUDGET_S = 30.0
LOGIN_ATTEMPT_S = 2.0


def endpoint_from_env(flag: str | None = None) -> str:
    return flag or os.environ.get(ENV_ENDPOINT) or DEFAULT_ENDPOINT


def is_loopback_host(host: str) -> bool:
    """True for an IP literal in 127.0.0.0/8 or ::1 (parsed, not a string prefix: the name
    ``127.0.0.1.nip.io`` resolves off-host) or the name ``localhost`` itself."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_loopback(endpoint: str) -> None:
    """Refuse any endpoint that is not on loopback: the bench never talks off this host.
    ``proto/host:port`` with host an IP literal (IPv6 in brackets) or ``localhost`` and a port
    in 1..65535; a Zenoh endpoint's ``#config`` / ``?metadata`` suffix is not accepted."""
    proto, _, addr = endpoint.partition("/")
    ok = proto in ("tcp", "udp", "unixsock-stream")
    if ok and proto != "unixsock-stream":
        host, sep, port = addr.rpartition(":")
        if host.startswith("[") and host.endswith("]"):
            host = host[1:-1]
        ok = bool(sep) and port.isdigit() and 0 < int(port) < 65536 and is_loopback_host(host)
    if not ok:
        raise ValueError(
            f"zenoh endpoint {endpoint!r} is not on loopback; use tcp/127.0.0.1:PORT "
            "(the bench stays on loopback)"
        )


def _base_config(mode: str, user: str | None = None, password: str | None = None) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password or ""))
    return cfg


def client_config(endpoint: str, user: str | None = None,
                  password: str | None = None,
                  connect_timeout_s: float | None = None) -> zenoh.Config:
    """``connect_timeout_s`` None: retry the router forever (a node: services in compose start
    in any order); a number: ``zenoh.open`` raises after that long (a command-line tool, which
    must fail with a message, not hang, when no router answers or it refuses the login)."""
    check_loopback(endpoint)
    cfg = _base_config("client", user, password)
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("listen/endpoints", "[]")
    if connect_timeout_s is None:
        cfg.insert_json5("connect/timeout_ms", "-1")
        cfg.insert_json5("connect/exit_on_failure", "false")
    else:
        cfg.insert_json5("connect/timeout_ms", str(max(1, int(connect_timeout_s * 1000))))
        cfg.insert_json5("connect/exit_on_failure", "true")
    # after a router restart (fault router_restart) reconnect within ~0.5 s, not zenoh's
    # default 1 s doubling backoff: the session re-declares its subscribers and publishers itself
    cfg.insert_json5("connect/retry", json.dumps(RECONNECT_RETRY))
    return cfg


def router_config(endpoint: str, extra: dict | None = None) -> zenoh.Config:
    check_loopback(endpoint)
    cfg = _base_config("router")
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("connect/endpoints", "[]")
    for key, value in (extra or {}).items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def open_client(endpoint: str | None = None, user: str | None = None,
                password: str | None = None, retries: int = 100,
                connect_timeout_s: float | None = None) -> zenoh.Session:
    """Open a client session.  A node (``connect_timeout_s`` None) tries for ``login_budget_s()``
    (the router may not be up yet: compose order), each attempt bounded, then raises
    ConnectionError saying whether nothing listened or the router did not accept the login
    (zenoh reports both as a timeout; a TCP probe tells them apart).  With ``connect_timeout_s``
    (a command-line tool) ``retries`` attempts of that long."""
    ep = endpoint_from_env(endpoint)
    user = user if user is not None else os.environ.get("ARCHYTAS_ZENOH_USER")
    password = password if password is not None else os.environ.get("ARCHYTAS_ZENOH_PASSWORD")
    last: Exception | None = None
    if connect_timeout_s is not None:
        for _ in range(max(1, retries)):
            try:
                return zenoh.open(client_config(ep, user, password, connect_timeout_s))
            except zenoh.ZError as exc:
                last = exc
                time.sleep(0.1)
        raise ConnectionError(f"cannot reach the zenoh router at {ep}: {last}")
    budget = login_budget_s()
    deadline = time.monotonic() + budget
    while True:
        attempt = max(0.2, min(LOGIN_ATTEMPT_S, deadline - time.monotonic()))
        try:
            return zenoh.open(client_config(ep, user, password, attempt))
        except zenoh.ZError as exc:
            last = exc
        if time.monotonic() >= deadline:
            break
        time.sleep(0.1)
    raise ConnectionError(login_failure(ep, user, budget, last))


def login_budget_s() -> float:
    raw = os.environ.get(ENV_LOGIN_S)
    try:
        v = float(raw) if raw else LOGIN_BUDGET_S
    except ValueError:
        raise ValueError(f"{ENV_LOGIN_S}={raw!r} must be seconds (a number)") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{ENV_LOGIN_S}={raw!r} must be seconds > 0")
    return v


def login_failure(ep: str, user: str | None, budget_s: float, last: Exception | None) -> str:
    """Why a node could not open its session: nothing listening, or a listening router that did
    not accept this login (a wrong or missing password under the bench's access control)."""
    import socket

    host, _, port = ep.partition("/")[2].rpartition(":")
    listening = False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
            listening = True
    except (OSError, ValueError):
        pass
    who = f"user {user!r}" if user else "no user (ARCHYTAS_ZENOH_USER unset)"
    if listening:
        return (f"the zenoh router at {ep} is listening but did not accept this session within "
                f"{budget_s:g} s: login refused for {who}? (ARCHYTAS_ZENOH_USER / "
                "ARCHYTAS_ZENOH_PASSWORD; a bench's logins are in RUN/zenoh/users.txt)")
    return f"nothing listens at {ep} (zenoh router) within {budget_s:g} s: {last}"


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )
