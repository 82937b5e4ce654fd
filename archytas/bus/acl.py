"""Zenoh access control for the bench's router (zenoh 1.x ``access_control`` + user/password auth).

Policy (default deny; anything not listed -- queries, liveliness, other keys -- is refused):

| node | may put | may subscribe |
| --- | --- | --- |
| flight_dynamics | truth, clock/done | clock acks, fault commands |
| gps_receiver | rover UBX | truth, clock/done, fault commands |
| reference_station | base RTCM 3 | truth, clock/done, fault commands |
| imu_can | (CAN carries its data) | truth, clock/done, fault commands |
| nav_computer | fault commands (INJECT_FAILURE) | rover UBX, base RTCM 3, clock/done, faults |
| recorder | -- | archytas/** |
| ground_station | -- | archytas/** |
| fault_injector | fault commands | fault state |
| launcher | -- | clock acks and done, logs, fault state |
| gnss_bridge | -- | rover UBX, base RTCM 3, clock/done |

(the nav computer never hears truth), and every node may put its own ``clock/ack/<node>``,
``log/<node>`` and ``fault/state/<node>``
(nobody may ack, log or report for another node).  Each node logs in as its node name
(``ARCHYTAS_ZENOH_USER``/``ARCHYTAS_ZENOH_PASSWORD``, read by ``zenoh_bus.open_client``).

Use::

    creds = make_credentials()                        # {user: password}, random per run
    acl_path = write_router_acl(run_dir / "zenoh", creds)   # JSON for ``router --acl FILE``
    env = node_env("nav_computer", creds)             # environment for that node's process
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from archytas.contracts import keys
from archytas.runio import write_atomic

PUB_MESSAGES = ["put", "delete"]

NODE_PUTS: dict[str, tuple[str, ...]] = {
    "flight_dynamics": (keys.TRUTH, keys.CLOCK_DONE),
    "gps_receiver": (keys.ROVER_UBX,),
    "reference_station": (keys.BASE_RTCM3,),
    "imu_can": (),
    "nav_computer": (keys.FAULT_CMD,),
    "recorder": (),
    "ground_station": (),
    "fault_injector": (keys.FAULT_CMD,),
    "launcher": (),
    "gnss_bridge": (),
}
NODE_SUBS: dict[str, tuple[str, ...]] = {
    "flight_dynamics": (keys.CLOCK_ACK_ALL, keys.FAULT_CMD),
    "gps_receiver": (keys.TRUTH, keys.CLOCK_DONE, keys.FAULT_CMD),
    "reference_station": (keys.TRUTH, keys.CLOCK_DONE, keys.FAULT_CMD),
    "imu_can": (keys.TRUTH, keys.CLOCK_DONE, keys.FAULT_CMD),
    # + the GNSS sources' lockstep acks: how far they have published (nav_computer.horizon rule 6)
    "nav_computer": (keys.ROVER_UBX, keys.BASE_RTCM3, keys.CLOCK_DONE, keys.FAULT_CMD,
                     keys.ack_key("gps_receiver"), keys.ack_key("reference_station"),
                     keys.ack_key("imu_can")),  # the IMU's ack: the clock while CAN is silent
    "recorder": (f"{keys.PREFIX}/**",),
    "ground_station": (f"{keys.PREFIX}/**",),
    "fault_injector": (f"{keys.FAULT_STATE}/**",),
    "launcher": (keys.CLOCK_ACK_ALL, keys.CLOCK_DONE, f"{keys.LOG}/**", f"{keys.FAULT_STATE}/**"),
    "gnss_bridge": (keys.ROVER_UBX, keys.BASE_RTCM3, keys.CLOCK_DONE),
}
OWN_KEYS = (keys.CLOCK_ACK, keys.LOG, keys.FAULT_STATE)  # + "/<node>"
USERS = tuple(NODE_PUTS)


def node_puts(node: str) -> list[str]:
    own = [f"{k}/{node}" for k in OWN_KEYS] if node not in ("fault_injector", "launcher") else []
    return list(NODE_PUTS[node]) + own


def acl_block(users: tuple[str, ...] = USERS) -> dict:
    """The ``access_control`` block: one subject per node (its username), a put rule (ingress)
    and a subscribe rule (declare_subscriber ingress, put/delete egress) for each."""
    rules, subjects, policies = [], [], []
    for u in users:
        mine = []
        puts = node_puts(u)
        if puts:
            rules.append({"id": f"put:{u}", "permission": "allow", "flows": ["ingress"],
                          "messages": PUB_MESSAGES, "key_exprs": puts})
            # a client publisher sends only while it knows of matching subscribers: the router
            # must be allowed to tell it (egress declare_subscriber) or it goes quiet after the
            # first samples.  On every key: a wildcard subscription (the recorder's archytas/**)
            # is declared with its own key expression, which no narrower rule includes.
            rules.append({"id": f"interest:{u}", "permission": "allow", "flows": ["egress"],
                          "messages": ["declare_subscriber"], "key_exprs": [f"{keys.PREFIX}/**"]})
            mine += [f"put:{u}", f"interest:{u}"]
        subs = list(NODE_SUBS[u])
        if subs:
            rules.append({"id": f"sub:{u}", "permission": "allow", "flows": ["ingress"],
                          "messages": ["declare_subscriber"], "key_exprs": subs})
            rules.append({"id": f"recv:{u}", "permission": "allow", "flows": ["egress"],
                          "messages": PUB_MESSAGES, "key_exprs": subs})
            mine += [f"sub:{u}", f"recv:{u}"]
        subjects.append({"id": u, "usernames": [u]})
        if mine:
            policies.append({"rules": mine, "subjects": [u]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_acl(dictionary_file: str | Path, users: tuple[str, ...] = USERS) -> dict:
    """The dict merged into the router config (``archytas.bus.router --acl FILE`` takes it as
    JSON)."""
    return {"transport/auth/usrpwd/dictionary_file": str(dictionary_file),
            "access_control": acl_block(users)}


def make_credentials(users: tuple[str, ...] = USERS) -> dict[str, str]:
    """A fresh random password per node (``secrets``: credentials are not part of the seeded
    run)."""
    return {u: secrets.token_urlsafe(18) for u in users}


def private_folder(path: str | Path) -> Path:
    """``path`` as a folder only its owner can enter (0700), created so or tightened."""
    d = Path(path)
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    return d


def write_dictionary(path: str | Path, creds: dict[str, str]) -> Path:
    """zenoh's usrpwd dictionary file: one ``user:password`` per line, in a 0700 folder, the file
    0600 from its creation (never readable by others, not even for a moment), atomically."""
    p = Path(path)
    private_folder(p.parent)
    for u, pw in creds.items():
        if ":" in u or "\n" in u or "\n" in pw:
            raise ValueError(f"user {u!r}: ':' and newlines are not allowed in credentials")
    return write_atomic(p, "".join(f"{u}:{pw}\n" for u, pw in creds.items()), mode=0o600)


def write_router_acl(folder: str | Path, creds: dict[str, str]) -> Path:
    """Write ``users.txt`` (dictionary) and ``acl.json`` (for ``router --acl``) into a 0700
    folder, both 0600; returns acl.json."""
    d = private_folder(folder)
    dict_path = write_dictionary(d / "users.txt", creds)
    return write_atomic(d / "acl.json", json.dumps(router_acl(dict_path.resolve(), tuple(creds)),
                                                   indent=2), mode=0o600)


def node_env(node: str, creds: dict[str, str]) -> dict[str, str]:
    """The environment a node's process needs to log in (zenoh_bus.open_client reads it)."""
    return {"ARCHYTAS_ZENOH_USER": node, "ARCHYTAS_ZENOH_PASSWORD": creds[node]}


# ---------------------------------------------------------------- finding a running bench's login
# A bench registers itself (launcher) under its router's port, so a command-line tool given only
# the endpoint (``archytas fault inject`` against ``archytas up``) finds the run folder and logs in
# with its own user from ``RUN/zenoh/users.txt``.  The registry holds paths, never passwords.

ENV_STATE_DIR = "ARCHYTAS_STATE_DIR"


def registry_dir() -> Path:
    """``$ARCHYTAS_STATE_DIR``, else ``$XDG_RUNTIME_DIR/archytas``, else ``~/.cache/archytas``;
    ``benches/`` inside it."""
    base = os.environ.get(ENV_STATE_DIR)
    if not base:
        xdg = os.environ.get("XDG_RUNTIME_DIR")
        base = str(Path(xdg) / "archytas") if xdg else str(Path.home() / ".cache" / "archytas")
    return Path(base) / "benches"


def _port(endpoint: str) -> int:
    tail = endpoint.rsplit(":", 1)[-1]
    if not tail.isdigit():
        raise ValueError(f"zenoh endpoint {endpoint!r} has no port")
    return int(tail)


def register_bench(endpoint: str, run_dir: str | Path, pid: int | None = None) -> Path:
    d = registry_dir()
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    path = d / f"{_port(endpoint)}.json"
    path.write_text(json.dumps({"endpoint": endpoint, "run_dir": str(Path(run_dir).resolve()),
                                "pid": os.getpid() if pid is None else pid}))
    return path


def unregister_bench(endpoint: str, pid: int | None = None) -> None:
    """Remove the entry if it is ours (a newer bench on the same port keeps its own)."""
    path = registry_dir() / f"{_port(endpoint)}.json"
    try:
        if json.loads(path.read_text()).get("pid") == (os.getpid() if pid is None else pid):
            path.unlink()
    except (OSError, ValueError):
        pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def registered_run_dir(endpoint: str) -> Path | None:
    """The run folder of the live bench registered for this endpoint's port, or None (none
    registered, the entry unreadable, or its launcher no longer running)."""
    try:
        entry = json.loads((registry_dir() / f"{_port(endpoint)}.json").read_text())
        pid, run_dir = int(entry["pid"]), Path(entry["run_dir"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return run_dir if _alive(pid) else None


def read_login(run_dir: str | Path, user: str) -> tuple[str, str]:
    """(user, password) of ``user`` in ``RUN/zenoh/users.txt``; ValueError naming the file when
    the file or the user is missing."""
    path = Path(run_dir) / "zenoh" / "users.txt"
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ValueError(f"no zenoh credentials at {path}: {exc.strerror}") from None
    for line in lines:
        u, sep, pw = line.partition(":")
        if sep and u == user:
            return u, pw
    raise ValueError(f"{path} has no login for {user!r}")
