"""The MAVLink monitor: a GCS on ``udpin:127.0.0.1:$ARCHYTAS_MAVLINK_PORT``.

It sends its own HEARTBEAT (MAV_TYPE_GCS) at 1 Hz, tracks link health (``link.LinkTracker``),
decodes the stream into ``telemetry.LiveState``, records every packet into ``telemetry.tlog``
(``TlogWriter``: the format pymavlink's mavlogfile and MAVProxy write, which QGroundControl and
Mission Planner open) and serves the dashboard.  Not a lockstep node: it leaves when it sees
``keys.CLOCK_DONE`` (after a short drain) or on SIGTERM.

MAVLink 2 signing (``archytas.mavlink_security``): with ``ARCHYTAS_MAVLINK_KEY`` or
``ARCHYTAS_MAVLINK_KEY_FILE`` set, the link speaks MAVLink 2, everything the monitor sends
(its HEARTBEAT, ``send_command_long`` / ``inject_failure``) is signed, and every received message
without a valid signature is dropped before the tlog and the dashboard (``SignedLink``), counted
in the report as ``signing.refused`` (``unsigned:<MSG>`` / ``bad_signature:<MSG>``).
"""

from __future__ import annotations

import json
import math
import os
import struct
import sys
import threading
import time
from pathlib import Path

from ground_station.link import LinkTracker
from ground_station.telemetry import LiveState

DEFAULT_MAVLINK_PORT = 14550
DEFAULT_DASHBOARD_PORT = 8765
GCS_SYSID = 255  # the usual GCS system id
DRAIN_S = 1.0


def mavutil():
    """pymavlink's mavutil with MAVLink 2 selected (mavutil reads MAVLINK20 at import)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil as mu

    return mu



RCVBUF_BYTES = 4 << 20


def _grow_receive_buffer(conn) -> int:
    """Ask for a 4 MiB receive buffer on the GCS socket (the default 208 KiB overflows when this
    process is descheduled while fast mode sends at several times real time: the kernel then
    drops datagrams, ``Udp: RcvbufErrors``).  SO_RCVBUF is capped at ``net.core.rmem_max``;
    as root SO_RCVBUFFORCE is tried first.  Returns the size the kernel granted (bytes)."""
    import socket

    sock = getattr(conn, "port", None)
    if not isinstance(sock, socket.socket):
        return 0
    for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RCVBUF_BYTES)
            break
        except OSError:
            continue
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))

class TlogWriter:
    """``.tlog``: per packet an 8-byte big-endian UNIX time in microseconds then the raw packet.
    A restarted ground station appends: the packets of the earlier process stay."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self._f = open(self.path, "ab")
        self.packets = 0
        self.bytes = 0
        self._lock = threading.Lock()

    def write(self, raw: bytes, unix_s: float | None = None) -> None:
        usec = int((time.time() if unix_s is None else unix_s) * 1e6)
        with self._lock:
            self._f.write(struct.pack(">Q", usec) + raw)
            self.packets += 1
            self.bytes += 8 + len(raw)

    def flush(self) -> None:
        with self._lock:
            self._f.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()


class Monitor:
    """One GCS link.  ``run(stop)`` loops until ``stop`` is set; usable in-process by tests."""

    def __init__(self, state: LiveState, mavlink_port: int, tlog_path: Path | None = None,
                 heartbeat_hz: float = 1.0, signing_key: bytes | None = None,
                 sim_epoch_unix_s: float | None = None):
        """``sim_epoch_unix_s``: the scenario's start; tlog stamps are then simulated time
        (``ground_station.tlog_clock``), else reception wall time."""
        mu = mavutil()
        self._mu = mu
        self.signing = None
        if signing_key is None:
            self.conn = mu.mavlink_connection(f"udpin:127.0.0.1:{mavlink_port}",
                                              source_system=GCS_SYSID,
                                              source_component=mu.mavlink.MAV_COMP_ID_MISSIONPLANNER)
        else:  # signing needs MAVLink 2 whatever MAVLINK20 said when mavutil was imported
            from archytas.mavlink_security import SignedLink, mavlink2_connection

            self.conn = mavlink2_connection(f"udpin:127.0.0.1:{mavlink_port}", GCS_SYSID,
                                            mu.mavlink.MAV_COMP_ID_MISSIONPLANNER)
            self.signing = SignedLink(signing_key)
            self.signing.install(self.conn)
        self.rcvbuf_bytes = _grow_receive_buffer(self.conn)
        self.acks: list[tuple[int, int]] = []  # COMMAND_ACK (command, result), in arrival order
        self.commands_sent = 0
        self.state = state
        self.link = LinkTracker()
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        from ground_station.tlog_clock import SimTimeStamper

        self.stamper = SimTimeStamper(sim_epoch_unix_s) if sim_epoch_unix_s is not None else None
        self.heartbeat_period_s = 1.0 / heartbeat_hz
        self.heartbeats_sent = 0
        self._last_hb = 0.0
        self.handler_errors: dict[str, int] = {}  # "<stage>:<exception>" -> failures

    def send_heartbeat(self) -> None:
        m = self._mu.mavlink
        try:
            self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0,
                                         m.MAV_STATE_ACTIVE)
            self.heartbeats_sent += 1
        except OSError:  # nobody to send to yet (udpin answers the last sender)
            pass

    def send_command_long(self, command: int, *params: float, target_system: int = 1,
                          target_component: int = 1) -> None:
        """COMMAND_LONG to the vehicle (signed when signing is on); the answer lands in ``acks``."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(target_system, target_component, command, 0, *p[:7])
        self.commands_sent += 1

    def inject_failure(self, unit: int, failure_type: int, instance: int = 0) -> None:
        """MAV_CMD_INJECT_FAILURE (420): param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3
        instance."""
        self.send_command_long(self._mu.mavlink.MAV_CMD_INJECT_FAILURE, unit,
                               failure_type, instance)

    def poll(self, timeout_s: float = 0.05) -> int:
        """Receive what is waiting (up to ``timeout_s`` for the first); returns messages handled."""
        now = time.monotonic()
        if now - self._last_hb >= self.heartbeat_period_s and getattr(self.conn, "clients", None):
            self._last_hb = now
            self.send_heartbeat()
        n = 0
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            self._handle(msg)
            n += 1
            msg = self.conn.recv_match(blocking=False)
        self.state.link = self.link.summary(time.monotonic())
        return n

    def _handle(self, msg) -> None:
        """One received message: link accounting, tlog, live picture.  Never raises: a failure
        is counted by stage (``handler_errors`` in the report) and printed once per kind."""
        try:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                return
            if mtype == "COMMAND_ACK":
                self.acks.append((int(msg.command), int(msg.result)))
            now = time.monotonic()
            self.link.on_message(msg, now)
        except Exception as exc:  # noqa: BLE001 -- one message never stops the monitor
            self._failed("link", exc)
            return
        if self.tlog is not None:
            try:
                self.tlog.write(bytes(msg.get_msgbuf()),
                                self.stamper.unix_s(msg) if self.stamper is not None else None)
            except OSError as exc:  # a full disk: reported, the monitor goes on
                self._failed("tlog", exc)
        self.state.on_mavlink(msg, now)

    def _failed(self, stage: str, exc: Exception) -> None:
        from archytas.runio import describe_os_error

        key = f"{stage}:{type(exc).__name__}"
        self.handler_errors[key] = self.handler_errors.get(key, 0) + 1
        if self.handler_errors[key] == 1:
            why = describe_os_error(exc) if isinstance(exc, OSError) else str(exc)
            print(f"ground_station: {stage} failed ({type(exc).__name__}: {why}); counted in "
                  "the report, further ones silently", file=sys.stderr)

    def run(self, stop: threading.Event, on_tick=None) -> None:
        while not stop.is_set():
            self.poll(0.05)
            if on_tick is not None:
                on_tick()

    def report(self) -> dict:
        s = self.link.summary(time.monotonic())
        return {
            "messages_per_type": dict(self.state.counts),
            "messages": s["received"],
            "packets_lost": s["lost"],
            "link_loss_pct": s["loss_pct"],
            "heartbeats_received": s["heartbeats"],
            "heartbeats_sent": self.heartbeats_sent,
            "rcvbuf_bytes": self.rcvbuf_bytes,
            "heartbeat_timeouts": s["heartbeat_timeouts"],
            "tlog_packets": self.tlog.packets if self.tlog else 0,
            "tlog_bytes": self.tlog.bytes if self.tlog else 0,
            "tlog_stamps": "sim time" if self.stamper is not None else "wall time",
            "statustext": len([e for e in self.state.events if e["source"].startswith("mavlink")]),
            "commands_sent": self.commands_sent,
            "command_acks": [{"command": c, "result": r} for c, r in self.acks],
            "signing": self.signing_report(),
            "handler_errors": {**self.handler_errors, **self.state.health()["handler_errors"]},
            "values_rejected": self.state.health()["rejected"],
        }

    def signing_report(self) -> dict:
        if self.signing is None:
            return {"signing": False}
        sg = self.conn.mav.signing
        return {**self.signing.stats(), "signed_received": int(sg.goodsig_count)}

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
        self.conn.close()


def _subscribe_bench(session, state: LiveState, done: threading.Event):
    """Truth (for errors; the ground station may see truth), the clock's Done and node events."""
    from archytas.contracts import keys
    from archytas.contracts.truth import TruthDecodeError, decode_truth
    from archytas.gpstime import SECONDS_PER_WEEK

    def on_truth(sample) -> None:
        try:
            s = decode_truth(sample.payload.to_bytes())
        except TruthDecodeError:
            return
        try:
            state.on_truth(s.gps_week * SECONDS_PER_WEEK + s.gps_tow_s, s.pos_ecef_m)
        except Exception as exc:  # noqa: BLE001 -- one sample never stops the monitor
            state.note_failure("truth", exc)

    def on_log(sample) -> None:
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        try:
            node = str(sample.key_expr).rsplit("/", 1)[-1]
            if not isinstance(d, dict):
                d = {"text": d}
            t_s = float(d.get("t_s", time.monotonic()))
            state.on_event(node, int(d.get("severity", 6)), str(d.get("text", d)),
                           t_s if math.isfinite(t_s) else time.monotonic())
        except Exception as exc:  # noqa: BLE001 -- one event never stops the monitor
            state.note_failure("log", exc)

    return [session.declare_subscriber(keys.TRUTH, on_truth),
            session.declare_subscriber(keys.CLOCK_DONE, lambda s: done.set()),
            session.declare_subscriber(f"{keys.LOG}/*", on_log)]


def main(ctx, args) -> int:
    import signal

    from ground_station.dashboard import DashboardServer
    from ground_station.runio import Geometry

    port = args.mavlink_port or int(os.environ.get("ARCHYTAS_MAVLINK_PORT", DEFAULT_MAVLINK_PORT))
    dport = (args.dashboard_port if args.dashboard_port is not None
             else int(os.environ.get("ARCHYTAS_DASHBOARD_PORT", DEFAULT_DASHBOARD_PORT)))
    state = LiveState(Geometry.from_scenario(ctx.scenario))
    stop, done = threading.Event(), threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    from archytas.mavlink_security import key_from_env

    key = key_from_env()
    mon = Monitor(state, port, ctx.run_dir / "telemetry.tlog", signing_key=key,
                  sim_epoch_unix_s=ctx.scenario.time.start_utc.timestamp())
    session, subs = None, []
    if not args.no_zenoh:
        from archytas.bus.zenoh_bus import open_client

        try:
            session = open_client(ctx.zenoh_endpoint)
            subs = _subscribe_bench(session, state, done)
        except ConnectionError as exc:
            print(f"ground_station: no Zenoh ({exc}); running without truth", file=sys.stderr)
    server = None
    if dport:
        try:
            server = DashboardServer(state.snapshot, dport).start()
            print(f"ground_station: dashboard {server.url}", file=sys.stderr)
        except OSError as exc:
            print(f"ground_station: dashboard port {dport} unavailable ({exc})", file=sys.stderr)
    print(f"ground_station: listening for MAVLink on udp 127.0.0.1:{port}"
          f"{' (MAVLink 2 signing on)' if key is not None else ''}", file=sys.stderr)
    last_line = 0.0
    done_at: float | None = None
    try:
        while not stop.is_set():
            mon.poll(0.05)
            now = time.monotonic()
            if done.is_set():
                done_at = done_at or now
                if now - done_at >= DRAIN_S:
                    break
            if args.text and now - last_line >= 0.2:
                last_line = now
                sys.stdout.write("\r\x1b[K" + state.text_line())
                sys.stdout.flush()
    finally:
        if args.text:
            sys.stdout.write("\n")
        rep = mon.report()
        rep["dashboard_port"] = server.port if server else 0
        mon.close()
        if server:
            server.stop()
        for s in subs:
            s.undeclare()
        if session is not None:
            session.close()
        ctx.write_report(rep)
        refused = rep["signing"].get("refused")
        print(f"ground_station: {rep['messages']} messages, loss {rep['link_loss_pct']:.2f} %, "
              f"{rep['heartbeats_received']} heartbeats"
              f"{', refused (signing) ' + str(rep['signing']['refused']) if refused else ''}",
              file=sys.stderr)
    return 0


def add_args(p) -> None:
    p.add_argument("--mavlink-port", type=int, default=None,
                   help=f"UDP port to listen on ($ARCHYTAS_MAVLINK_PORT, {DEFAULT_MAVLINK_PORT})")
    p.add_argument(
        "--dashboard-port",
        type=int,
        default=None,
        help=f"HTTP dashboard port ($ARCHYTAS_DASHBOARD_PORT, {DEFAULT_DASHBOARD_PORT}; 0 = off)",
    )
    p.add_argument("--text", action="store_true", help="one updating summary line on the terminal")
    p.add_argument("--no-zenoh", action="store_true", help="do not join the bench (no truth)")
