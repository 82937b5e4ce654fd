"""What ground stations send the navigation computer, and the answers.

Every datagram is parsed, from a clean parser state (MAVLink on UDP never splits a frame across
datagrams, so a sender's broken frame cannot swallow the next sender's message), by one
pymavlink parser (MAVLink 2 ``common``; signatures checked with
``archytas.mavlink_security``'s verify-first check when a key is configured).  Its sender becomes
a peer of the endpoint it arrived on (``endpoints.UdpEndpoint.heard``), marked signed when the
message carried a valid signature.

Authorisation (``archytas.mavlink_security.needs_signature``): reads are answered to anyone
(HEARTBEAT, PARAM_REQUEST_LIST / READ, MISSION_REQUEST_LIST, REQUEST_MESSAGE,
SET/GET_MESSAGE_INTERVAL, GET_HOME_POSITION); what changes state (PARAM_SET, other
COMMAND_LONG / COMMAND_INT, mission uploads) needs a valid signature unless the node runs with
the explicit unsigned opt-out.  A refused command is answered COMMAND_ACK DENIED, a refused
PARAM_SET with the unchanged PARAM_VALUE (and a STATUSTEXT saying why), a refused mission upload
MISSION_ACK DENIED.  All peers share one telemetry stream, so while signing is required an
unsigned SET_MESSAGE_INTERVAL may raise a rate or restore a default but not slow a message
below its default or switch it off (DENIED).  MAV_CMD_INJECT_FAILURE also needs
``SYS_FAILURE_EN`` = 1 (off by default; DENIED while off).

No datagram can stop navigation: each handler runs guarded; an exception is counted
(``errors[<MSG>]``) and logged (the first ``LOG_FIRST`` per message type).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mav2

from nav_computer.mavlink import gcs

if TYPE_CHECKING:
    from nav_computer.mavlink_out import MavlinkOut

LOG = logging.getLogger("nav_computer.mavlink")
LOG_FIRST = 5
FAILURE_ENABLE_PARAM = "SYS_FAILURE_EN"


def _reset(rx) -> None:
    """A pymavlink parser back to "expecting a new frame" (its own initial state)."""
    rx.buf = bytearray()
    rx.buf_index = 0
    rx.expected_length = mav2.HEADER_LEN_V1 + 2
    rx.have_prefix_error = False


class Inbound:
    def __init__(self, out: MavlinkOut) -> None:
        self.out = out
        self.rx_counts: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self.last_error = ""
        self._streams: dict[tuple[int, tuple[str, int]], Any] = {}  # TCP parsers

    # ------------------------------------------------------------------ reading
    def poll(self) -> list[tuple[str, float]]:
        """Read every endpoint; answer what arrived.  Returns the parameters changed."""
        changed: list[tuple[str, float]] = []
        out = self.out
        for ep in out.endpoints:
            for data, addr in ep.recv_all():
                if ep.stream:  # TCP: a frame may span reads; one parser per connection
                    rx = self._streams.get((id(ep), addr))
                    if rx is None:
                        rx = self._streams[(id(ep), addr)] = out.new_parser()
                else:
                    rx = out._rx
                    _reset(rx)  # a frame never spans datagrams: one sender's junk stays its own
                try:
                    msgs = rx.parse_buffer(data) or []
                except Exception as exc:  # noqa: BLE001 -- a datagram never stops navigation
                    self._error("PARSE", exc)
                    continue
                for m in msgs:
                    name = m.get_type()
                    self.rx_counts[name] += 1
                    if name == "BAD_DATA":
                        continue
                    ep.heard(addr, bool(getattr(m, "_signed", False)))
                    try:
                        changed.extend(self.handle(m))
                    except Exception as exc:  # noqa: BLE001 -- counted, logged, never fatal
                        self._error(name, exc)
            for addr in getattr(ep, "closed", ()):
                self._streams.pop((id(ep), addr), None)
            if ep.stream:
                ep.closed.clear()
        return changed

    def _error(self, name: str, exc: Exception) -> None:
        self.errors[name] += 1
        self.last_error = f"{name}: {type(exc).__name__}: {exc}"
        if self.errors[name] <= LOG_FIRST:
            LOG.warning("MAVLink %s handler failed: %s: %s", name, type(exc).__name__, exc)

    def _for_us(self, m) -> bool:
        out = self.out
        return getattr(m, "target_system", out.system_id) in (0, out.system_id) and getattr(
            m, "target_component", out.component_id) in (0, out.component_id)

    # ------------------------------------------------------------------ dispatch
    def handle(self, m) -> list[tuple[str, float]]:
        name = m.get_type()
        if not self._for_us(m):
            return []
        out = self.out
        if not out.auth.check(m).accept:
            self._refuse(m, name)
            return []
        if name == "HEARTBEAT":
            if m.type == mav2.MAV_TYPE_GCS:
                out.gcs.heard(time.monotonic())
        elif name in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m)
        elif name == "PARAM_REQUEST_LIST":
            for pid in out.params.ids():
                out.param_value(pid)
        elif name == "PARAM_REQUEST_READ":
            ids = out.params.ids()
            pid = m.param_id
            if 0 <= m.param_index < len(ids):
                out.param_value(ids[m.param_index])
            elif pid in ids:
                out.param_value(pid)
        elif name == "PARAM_SET":
            return self._param_set(m)
        elif name == "MISSION_REQUEST_LIST":
            out._send(out.mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                  m.mission_type))
        elif name in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            self._mission_ack(m, mav2.MAV_MISSION_INVALID_SEQUENCE)  # the mission is empty
        elif name == "MISSION_CLEAR_ALL":
            self._mission_ack(m, mav2.MAV_MISSION_ACCEPTED)  # nothing to clear
        elif name == "MISSION_COUNT":
            # no mission is flown by a navigation computer: an upload is refused, except "0 items"
            self._mission_ack(m, mav2.MAV_MISSION_ACCEPTED if m.count == 0
                              else mav2.MAV_MISSION_UNSUPPORTED)
        return []

    def _refuse(self, m, name: str) -> None:
        out = self.out
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            out.command_ack(m, mav2.MAV_RESULT_DENIED)
        elif name == "PARAM_SET":
            out.statustext(mav2.MAV_SEVERITY_WARNING, f"PARAM_SET {m.param_id}: needs signing")
            if m.param_id in out.params.ids():
                out.param_value(m.param_id)
        elif name.startswith("MISSION_"):
            self._mission_ack(m, mav2.MAV_MISSION_DENIED)

    def _mission_ack(self, m, result: int) -> None:
        out = self.out
        out._send(out.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(), result,
                                            getattr(m, "mission_type", 0)))

    def _param_set(self, m) -> list[tuple[str, float]]:
        out = self.out
        pid = m.param_id
        try:
            value = out.params.set(pid, float(m.param_value))
        except KeyError:
            out.statustext(mav2.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown {pid}")
            return []
        except ValueError as exc:
            out.statustext(mav2.MAV_SEVERITY_WARNING, f"PARAM_SET refused: {exc}"[:50])
            out.param_value(pid)
            return []
        if out.on_param_set is not None:
            out.on_param_set(pid, value)
        out.param_value(pid)
        return [(pid, value)]

    # ------------------------------------------------------------------ commands
    def _command(self, m) -> None:
        out = self.out
        cmd = int(m.command)
        if cmd == mav2.MAV_CMD_REQUEST_MESSAGE:
            name = gcs.message_name(m.param1)
            if name is None:
                out.command_ack(m, mav2.MAV_RESULT_DENIED)
            elif name not in gcs.REQUESTABLE:
                out.command_ack(m, mav2.MAV_RESULT_UNSUPPORTED)
            elif not out.can_send_now(name):
                out.command_ack(m, mav2.MAV_RESULT_TEMPORARILY_REJECTED)  # e.g. no home yet
            else:
                out.command_ack(m, mav2.MAV_RESULT_ACCEPTED)
                out.send_now(name)
        elif cmd == mav2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            out.command_ack(m, mav2.MAV_RESULT_ACCEPTED)
            out.send_now("AUTOPILOT_VERSION")
        elif cmd == mav2.MAV_CMD_GET_HOME_POSITION:
            ok = out.can_send_now("HOME_POSITION")
            out.command_ack(m, mav2.MAV_RESULT_ACCEPTED if ok
                            else mav2.MAV_RESULT_TEMPORARILY_REJECTED)
            if ok:
                out.send_now("HOME_POSITION")
        elif cmd == mav2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = gcs.message_name(m.param1)
            d = gcs.interval_decision(name, float(m.param2))
            if (d.result == mav2.MAV_RESULT_ACCEPTED and name is not None
                    and d.rate_hz is not None and out.auth.require_signing
                    and not getattr(m, "_signed", False)
                    and d.rate_hz < out.default_rate_hz(name)):
                # every peer shares one stream: an unsigned sender may ask for more, never for
                # less than the default (it would silence the telemetry of every GCS)
                out.statustext(mav2.MAV_SEVERITY_WARNING, f"{name} slower/off: needs signing")
                out.command_ack(m, mav2.MAV_RESULT_DENIED)
                return
            if d.result == mav2.MAV_RESULT_ACCEPTED and name is not None:
                out.set_rate(name, d.rate_hz)
            out.command_ack(m, d.result)
        elif cmd == mav2.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = gcs.message_name(m.param1)
            if name is None:
                out.command_ack(m, mav2.MAV_RESULT_DENIED)
                return
            out.command_ack(m, mav2.MAV_RESULT_ACCEPTED)
            out._send(out.mav.message_interval_encode(int(m.param1), out.interval_us(name)))
        elif cmd == mav2.MAV_CMD_INJECT_FAILURE and out.params_value(FAILURE_ENABLE_PARAM) < 0.5:
            out.statustext(mav2.MAV_SEVERITY_WARNING, "failure injection off: SYS_FAILURE_EN=0")
            out.command_ack(m, mav2.MAV_RESULT_DENIED)
        else:
            result = mav2.MAV_RESULT_UNSUPPORTED
            if out.on_command is not None:
                try:
                    result = int(out.on_command(m))
                except Exception as exc:  # noqa: BLE001 -- a command never stops navigation
                    self._error(f"COMMAND {cmd}", exc)
                    result = mav2.MAV_RESULT_FAILED
            out.command_ack(m, result)
