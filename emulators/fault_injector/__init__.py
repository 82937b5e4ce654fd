"""The bench's fault injector: runtime fault commands on Zenoh (``keys.FAULT_CMD``).

    archytas fault inject --target T --type K [--start S] [--duration D] [--param k=v ...] [--id ID]
    archytas fault clear (--id ID | --target T [--type K] | --all) [--start S]
    archytas fault list-kinds [--json]
    archytas fault mavlink UNIT TYPE [INSTANCE]      what MAV_CMD_INJECT_FAILURE would do
    archytas fault mavlink UNIT TYPE [INSTANCE] --send udpout:127.0.0.1:PORT [--timeout S]
                                                     send it to a nav computer listening there
                                                     (``--mavlink udpin:127.0.0.1:PORT``) and
                                                     print its COMMAND_ACK; signed (MAVLink 2)
                                                     when $ARCHYTAS_MAVLINK_KEY(_FILE) is set
    common flags: --zenoh ENDPOINT (default $ARCHYTAS_ZENOH), --dry-run (print, do not publish),
                  --run-dir RUN (default $ARCHYTAS_RUN_DIR: the fault_injector's login is read
                  from RUN/zenoh/users.txt unless $ARCHYTAS_ZENOH_USER is set),
                  --connect-timeout S (default 5: no router by then -> exit 1, never a hang)

Times are simulation seconds since scenario start; no ``--start`` means "now" (when each node
processes the command).  Exit status: 0 sent, 2 bad input (one message naming the key and the
allowed values), 1 the router cannot be reached (``mavlink --send``: no COMMAND_ACK within
``--timeout``), 3 (``mavlink --send``) answered, but not ACCEPTED.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys

from archytas.contracts import keys
from archytas.contracts.faults import (
    CATALOGUE,
    FAILURE_TYPE,
    FAILURE_UNIT,
    FaultError,
    clear,
    describe_kinds,
    encode_command,
    inject,
    mavlink_to_command,
    validate_fault,
)

EXIT_OK, EXIT_NO_ROUTER, EXIT_BAD_INPUT, EXIT_NOT_ACCEPTED = 0, 1, 2, 3
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED",
                    3: "UNSUPPORTED", 4: "FAILED"}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse exits 2 with usage; keep that, but raise for cli()
        raise FaultError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="archytas fault", description="inject or clear faults at run time (Zenoh)")
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(sp):
        sp.add_argument("--zenoh", default=None,
                        help="router endpoint ($ARCHYTAS_ZENOH, tcp/127.0.0.1:7447)")
        sp.add_argument("--dry-run", action="store_true",
                        help="print the command JSON, do not publish")
        sp.add_argument("--run-dir", default=None,
                        help="run folder whose zenoh/users.txt holds the fault_injector login "
                             "($ARCHYTAS_RUN_DIR)")
        sp.add_argument("--connect-timeout", type=float, default=5.0,
                        help="seconds to reach the router (default 5)")

    i = sub.add_parser("inject", help="inject a fault")
    i.add_argument("--target", required=True)
    i.add_argument("--type", required=True, dest="kind")
    i.add_argument("--start", type=float, default=None, help="sim s (default: now)")
    i.add_argument("--duration", type=float, default=0.0, help="sim s (0 = until cleared)")
    i.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    i.add_argument("--id", default=None, help="fault id (default: generated); the same id replaces")
    common(i)
    c = sub.add_parser("clear", help="clear faults")
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--id", default=None)
    g.add_argument("--target", default=None)
    g.add_argument("--all", action="store_true")
    c.add_argument("--type", default=None, dest="kind", help="with --target: only this kind")
    c.add_argument("--start", type=float, default=None, help="sim s (default: now)")
    common(c)
    k = sub.add_parser("list-kinds", help="the catalogue: kinds, targets, parameters and defaults")
    k.add_argument("--json", action="store_true")
    m = sub.add_parser("mavlink",
                       help="show what MAV_CMD_INJECT_FAILURE(unit, type, instance) maps to")
    m.add_argument("unit", help=f"FAILURE_UNIT name or number ({', '.join(FAILURE_UNIT)})")
    m.add_argument("type", help=f"FAILURE_TYPE name or number ({', '.join(FAILURE_TYPE)})")
    m.add_argument("instance", nargs="?", type=int, default=0)
    m.add_argument("--send", default=None, metavar="udpout:127.0.0.1:PORT",
                   help="send MAV_CMD_INJECT_FAILURE there and wait for its COMMAND_ACK")
    m.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the COMMAND_ACK")
    m.add_argument("--sysid", type=int, default=255, help="our MAVLink system id (a GCS: 255)")
    return p


def send_inject_failure(endpoint: str, unit: int, failure_type: int, instance: int,
                        timeout_s: float = 3.0,
                        key: bytes | None = None, sysid: int = 255, target_system: int = 1,
                        target_component: int = 1) -> int | None:
    """MAV_CMD_INJECT_FAILURE over MAVLink 2 to ``endpoint`` (``udpout:127.0.0.1:PORT``, loopback
    only), signed with ``key`` when given (``mavlink_security.SignedLink``: answers without a
    valid signature are ignored); returns the COMMAND_ACK result, None if none came."""
    import time

    from archytas.mavlink_security import SignedLink, mavlink2_connection

    kind, _, rest = endpoint.partition(":")
    host, _, port = rest.rpartition(":")
    if kind != "udpout" or not port.isdigit() or not (host.startswith("127.")
                                                      or host == "localhost"):
        raise FaultError(f"--send {endpoint!r}: expected udpout:127.0.0.1:PORT (loopback only)")
    conn = mavlink2_connection(endpoint, sysid, 190)
    try:
        if key is not None:
            SignedLink(key).install(conn)
        conn.mav.command_long_send(target_system, target_component, 420, 0, float(unit),
                                   float(failure_type),
                                   float(instance), 0, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=min(left, 0.2))
            if m is not None and m.command == 420:
                return int(m.result)
        return None
    finally:
        conn.close()


def _params(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for it in items:
        k, sep, v = it.partition("=")
        if not sep or not k.strip():
            raise FaultError(f"--param {it!r} must be KEY=VALUE")
        out[k.strip()] = v
    return out


def _enum(text: str, table: dict[str, int], what: str) -> int:
    t = text.upper().removeprefix(f"FAILURE_{what}_")
    for cand in (t, f"SENSOR_{t}", f"SYSTEM_{t}"):
        if cand in table:
            return table[cand]
    try:
        return int(text)
    except ValueError:
        raise FaultError(f"{what.lower()} {text!r}; allowed: {', '.join(table)} "
                         "or a number") from None


def build_command(a: argparse.Namespace):
    if a.cmd == "inject":
        fid = a.id or f"cli.{a.target}.{a.kind}.{secrets.token_hex(3)}"
        spec = validate_fault(a.target, a.kind, a.start, a.duration, _params(a.param), fault_id=fid,
                              source="cli", where="fault", coerce=True)
        return inject(spec)
    if a.all:
        return clear(start_s=a.start, source="cli")
    if a.kind is not None and a.target is None:
        raise FaultError("clear --type needs --target")
    return clear(fault_id=a.id, target=a.target, kind=a.kind, start_s=a.start, source="cli")


USER = "fault_injector"


def login_from_run_dir(run_dir: str | None) -> tuple[str | None, str | None]:
    """(user, password) of the fault injector: $ARCHYTAS_ZENOH_USER/PASSWORD when set, else its
    line of RUN/zenoh/users.txt (the launcher's per-run credentials), else (None, None)."""
    import os
    from pathlib import Path

    if os.environ.get("ARCHYTAS_ZENOH_USER"):
        return os.environ["ARCHYTAS_ZENOH_USER"], os.environ.get("ARCHYTAS_ZENOH_PASSWORD")
    folder = run_dir or os.environ.get("ARCHYTAS_RUN_DIR")
    if not folder:
        return None, None
    try:
        lines = (Path(folder) / "zenoh" / "users.txt").read_text().splitlines()
    except OSError:
        return None, None
    for line in lines:
        user, sep, password = line.partition(":")
        if sep and user == USER:
            return user, password
    return None, None


def publish(payload: bytes, endpoint: str | None, run_dir: str | None = None,
            connect_timeout_s: float = 5.0) -> None:
    from archytas.bus.zenoh_bus import open_client, reliable_publisher

    user, password = login_from_run_dir(run_dir)
    session = open_client(endpoint, user=user, password=password,
                          connect_timeout_s=connect_timeout_s)
    try:
        pub = reliable_publisher(session, keys.FAULT_CMD)
        pub.put(payload)
        pub.undeclare()
    finally:
        session.close()


def cli(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        a = _parser().parse_args(argv)
        if a.cmd == "list-kinds":
            if a.json:
                print(json.dumps({k.kind: {"group": k.group, "targets": list(k.targets),
                                           "doc": k.doc,
                                           "applied_by": k.applied_by,
                                           "params": {p.name: {"type": p.type, "default": None
                                                               if p.required else p.default,
                                                               "required": p.required,
                                                               "lo": p.lo, "hi": p.hi,
                                                               "choices": list(p.choices),
                                                               "doc": p.doc}
                                                      for p in k.params}}
                                  for k in CATALOGUE.values()}, indent=2))
            else:
                print(describe_kinds())
            return EXIT_OK
        if a.cmd == "mavlink":
            req = mavlink_to_command(
                _enum(a.unit, FAILURE_UNIT, "UNIT"), _enum(a.type, FAILURE_TYPE, "TYPE"), a.instance
            )
            result = {v: k for k, v in {"ACCEPTED": 0, "TEMPORARILY_REJECTED": 1, "DENIED": 2,
                                        "UNSUPPORTED": 3, "FAILED": 4}.items()}[req.result]
            if a.send is not None:
                from archytas.mavlink_security import key_from_env

                key = key_from_env()
                got = send_inject_failure(
                    a.send,
                    _enum(a.unit, FAILURE_UNIT, "UNIT"),
                    _enum(a.type, FAILURE_TYPE, "TYPE"),
                    a.instance,
                    a.timeout,
                    key,
                    a.sysid,
                )
                if got is None:
                    print(f"error: no COMMAND_ACK from {a.send} within {a.timeout} s"
                          f"{' (signed)' if key else ' (unsigned)'}", file=sys.stderr)
                    return EXIT_NO_ROUTER
                print(f"COMMAND_ACK result: MAV_RESULT_{MAV_RESULT_NAMES.get(got, got)} "
                      f"(from {a.send})")
                return EXIT_OK if got == 0 else EXIT_NOT_ACCEPTED
            print(f"COMMAND_ACK result: MAV_RESULT_{result} ({req.reason})")
            if req.command is not None:
                print(encode_command(req.command).decode())
            return EXIT_OK
        cmd = build_command(a)
    except FaultError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    payload = encode_command(cmd)
    print(payload.decode())
    if a.dry_run:
        return EXIT_OK
    try:
        publish(payload, a.zenoh, a.run_dir, a.connect_timeout)
    except ValueError as exc:  # endpoint not on loopback
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ConnectionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_NO_ROUTER
    return EXIT_OK
