"""MAVLink 2 output of the navigation computer, as a ground station expects it from a vehicle.

Endpoints (``nav_computer.mavlink.endpoints``): pymavlink connection strings; ``udpout`` sends to
one peer, ``udpin`` answers every ground station that speaks to it, ``tcpin`` serves every TCP
connection.  System ``system_id`` (1),
component ``component_id`` (1, MAV_COMP_ID_AUTOPILOT1).  Encoding by pymavlink's generated
MAVLink 2 ``common`` dialect; ``mavutil`` is not imported (its import sets environment
variables).  What arrives is answered by ``nav_computer.mavlink.inbound`` (parameters,
commands, message requests and intervals, the empty mission, signing).

Rates are in SIM time (``sim_t_s`` = seconds since the scenario start; ``time_boot_ms`` = that in
ms), so in fast mode the messages go out faster than wall time (in realtime mode sim time is
wall time).  SET_MESSAGE_INTERVAL changes any message of the table with a rate; REQUEST_MESSAGE
sends any of them, plus AUTOPILOT_VERSION, GPS_RAW_INT and GPS2_RAW, at once:

| message | rate (sim time) | content |
| --- | --- | --- |
| HEARTBEAT | 1 Hz | MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC, custom_mode = ``gcs.custom_mode`` of the nav mode, system_status from health |
| SYS_STATUS | 1 Hz | present / enabled / health bits for 3D gyro, 3D accel, GPS, AHRS; comm errors and drop rate |
| SYSTEM_TIME | 1 Hz | time_unix_usec from the GPS time of the newest IMU sample (GPS - leap seconds + 1980-01-06), time_boot_ms = sim time |
| GPS_RAW_INT | each GNSS epoch | fix type 3D or DGPS (NO_FIX, no position, before the first solution), satellites, eph/epv = HDOP/VDOP x 100, h_acc/v_acc, alt MSL, alt_ellipsoid |
| GPS2_RAW | each GNSS epoch | the same fix, plus dgps_numch (satellites corrected) and dgps_age (ms; UINT32_MAX before any correction) |
| NAMED_VALUE_INT | each GNSS epoch | ``SATS_USED`` (fused by the estimator), ``SATS_EXCL`` (excluded by integrity) |
| GLOBAL_POSITION_INT, ATTITUDE | ``pos_rate_hz`` (50) | output predicted to the newest IMU sample; alt MSL (EGM96), relative_alt above the scenario origin; no GLOBAL_POSITION_INT before the first solution |
| LOCAL_POSITION_NED | ``local_rate_hz`` (10) | NED relative to the scenario origin |
| LOCAL_POSITION_NED_COV | ``local_rate_hz`` (10) | the same, MAV_ESTIMATOR_TYPE_GPS_INS, with the horizon solution's position / velocity covariance rotated to NED (upper triangle of the 9x9; the acceleration rows, not estimated, NaN) |
| ESTIMATOR_STATUS | ``status_rate_hz`` (5) | flags, test ratios, horizontal / vertical accuracy (1 sigma); an integrity alarm clears the absolute-position bits of its axis |
| NAMED_VALUE_FLOAT | ``status_rate_hz`` (5) | ``HPL``, ``VPL``: the protection levels the alarm uses (m; inf = not available; ``nav_computer.integrity``) |
| VIBRATION | ``vibration_rate_hz`` (2) | per-axis accelerometer vibration metric (m/s^2, high-passed sigma, ``imu_checks``), clipping_0 = accel saturated samples; NAMED_VALUE_FLOAT ``GYRO_VIBE`` = the largest gyro axis metric (rad/s) |
| VFR_HUD, ALTITUDE | 5 Hz | ground speed, heading, MSL altitude, climb rate (airspeed NaN, throttle 0: no air data); ALTITUDE amsl / local (above origin) / relative (above home) |
| EXTENDED_SYS_STATE | 1 Hz | VTOL and landed state undefined (nothing on board measures them) |
| HOME_POSITION | when set, then 0.2 Hz | the first real GNSS fix (``gcs.Home``) |
| AUTOPILOT_VERSION | on request | capabilities MAVLINK2, COMMAND_INT, PARAM_ENCODE_C_CAST (``gcs.CAPABILITIES``) |
| STATUSTEXT | on every mode change | DGPS lost / regained, coasting / regained, satellite excluded / readmitted, integrity alarm / cleared |
| PARAM_VALUE | on request | PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET |

The ENU -> NED conversion of the bench happens here and only here (``archytas.frames.enu_to_ned``).

Sequence numbers: one pymavlink encoder packs each message once and the same bytes go to every
peer of every endpoint, so every link sees one counter incrementing by one per message (an
endpoint with no peer yet, a ``udpin`` before a GCS spoke, skips messages and counts them in
``unsent``).  A gap a GCS sees is therefore a datagram lost between the sockets:
``send_errors`` here, or the receiver's socket buffer overflowing when it reads slower than fast
mode sends.

Cost: ``tick`` is called at every IMU sample but returns at once unless a message is due; the
output and the status it sends are computed only then (callables), so packing runs at the
message rates only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav2

from nav_computer.mavlink import gcs, rtcm_inject
from nav_computer.mavlink.endpoints import (
    SOCKET_BUFFER_BYTES,
    UdpEndpoint,
    open_endpoint,
    parse_endpoint,
    resolve_endpoints,
)
from nav_computer.mavlink.fastpack import _FAST_OK, FastPacker, ned_covariance_upper
from nav_computer.mavlink.gcs_link import GcsLink
from nav_computer.mavlink.inbound import Inbound
from nav_computer.mavlink.telemetry import (
    GPS_UNIX_OFFSET_S,
    SENSORS,
    UINT32_MAX,
    TelemetryMessages,
    _clamp_int,
    enu_to_ned,
)
from nav_computer.mavlink.types import GpsRaw, NavStatus, estimator_flags
from nav_computer.output import TangentPlane
from nav_computer.params import ParamStore

__all__ = ["MavlinkOut", "NavStatus", "GpsRaw", "estimator_flags", "FastPacker",
           "ned_covariance_upper", "UdpEndpoint", "parse_endpoint", "resolve_endpoints",
           "enu_to_ned", "SOCKET_BUFFER_BYTES", "MODES", "SENSORS",
           "GPS_UNIX_OFFSET_S", "UINT32_MAX"]


SYSTEM_ID = 1
COMPONENT_ID = mav2.MAV_COMP_ID_AUTOPILOT1
DEFAULT_LEAP_S = 18  # GPS - UTC since 2017-01-01 (until a receiver says otherwise)
MODES = gcs.MODES
# the scheduled groups: one slot per group, each message of it sent unless a GCS set its own rate
GROUPS = {"hb": ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME"),
          "pos": ("GLOBAL_POSITION_INT", "ATTITUDE"),
          "local": ("LOCAL_POSITION_NED", "LOCAL_POSITION_NED_COV"),
          "est": ("ESTIMATOR_STATUS",), "vib": ("VIBRATION",)}
_GROUP_OF = {name: g for g, names in GROUPS.items() for name in names}
_NEEDS_FIX = frozenset({"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "LOCAL_POSITION_NED_COV",
                        "VFR_HUD", "ALTITUDE"})


class _Writer:
    def __init__(self, endpoints: list[UdpEndpoint]):
        self.endpoints = endpoints

    def write(self, buf: bytes) -> None:
        for e in self.endpoints:
            e.send(buf)


# the largest lead of the bench clock over IMU samples still to come whose slots stay open: the
# longest CAN delay the fault catalogue accepts (archytas.contracts.faults.CAN_MAX_DELAY_S)
MAX_CLOCK_LEAD_S = 10.0
# a tick this close below a slot boundary counts in the next slot: sim times reach here as GPS
# seconds minus the scenario start (~1.4e9 s, whose ulp is 2.4e-7 s), and the IMU's ack times on
# the 20 ms grid would otherwise land in the slot before theirs (up to one slot in three lost
# while the acks are the clock)
SLOT_EPS_S = 1e-6


class _Slots:
    """The send slots of one schedule on the sim-time grid ``k / rate_hz``: each slot is sent at
    most once, by the first tick that falls in it, whatever order the ticks come in.

    Two tick sources, each monotone in sim time: the newest IMU sample (``tick``) and the bench
    clock (``tick(clock=True)``, while the CAN stream is silent or sparse).  In fast mode the
    clock (the IMU's lockstep acks, on Zenoh) and the samples (on CAN) interleave as the wall
    clock has it, and with a delayed CAN link the clock runs ahead of samples that are still to
    come.  A clock tick therefore takes its own slot only: the slots it jumped over stay open
    (``holes``) for those samples, and a sample closes every hole below its own slot (the clock
    never ticks behind the newest sample, so nothing else could fill them).  The slots sent in a
    window are then the union of the samples' and the clock's slots: the same for any
    interleaving of the same two streams."""

    __slots__ = ("rate_hz", "last", "holes")

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = float(rate_hz)
        self.last: int | None = None  # the highest slot sent
        self.holes: set[int] = set()  # slots below ``last`` a clock tick jumped over

    def take(self, t_s: float, clock: bool = False) -> bool:
        """True (and the slot taken) when the slot of ``t_s`` has not been sent yet."""
        slot = math.floor((t_s + SLOT_EPS_S) * self.rate_hz)
        last, holes = self.last, self.holes
        if last is None or slot > last:
            if not clock:
                holes.clear()
            elif last is not None and slot > last + 1:
                lo = max(last + 1, slot - math.ceil(MAX_CLOCK_LEAD_S * self.rate_hz))
                holes.update(range(lo, slot))
            self.last = slot
            return True
        if not holes:
            return False
        hit = slot in holes
        if not clock:  # no later sample is older: the holes up to this one are closed
            self.holes = {h for h in holes if h > slot}
        elif hit:
            holes.discard(slot)
        return hit

    def next_due_s(self) -> float:
        """The earliest sim time at which ``take`` can be True (1e-9 s margin below it)."""
        k = self.last + 1 if self.last is not None else -math.inf
        if self.holes:
            k = min(k, min(self.holes))
        return k / self.rate_hz - SLOT_EPS_S - 1e-9


def _value(x):
    return x() if callable(x) else x


class MavlinkOut(TelemetryMessages):
    """Schedules and sends the message set above (the encoders: ``TelemetryMessages``);
    ``poll`` answers what ground stations send."""

    def __init__(self, endpoints: list, params: ParamStore, plane: TangentPlane,
                 on_param_set: Callable[[str, float], None] | None = None,
                 pos_rate_hz: float = 50.0, local_rate_hz: float = 10.0,
                 status_rate_hz: float = 5.0, start_gps_s: float = 0.0,
                 leap_s: int = DEFAULT_LEAP_S, signing_key: bytes | None = None,
                 on_command: Callable[[object], int] | None = None,
                 vibration_rate_hz: float = 2.0, allow_unsigned: bool = False,
                 system_id: int = SYSTEM_ID, component_id: int = COMPONENT_ID):
        from archytas.mavlink_security import CommandAuthenticator, signing_timestamp

        # endpoints named by the caller may be off loopback (resolve_endpoints checked them)
        self.endpoints = [open_endpoint(s, allow_remote=True) for s in endpoints]
        self._writer = _Writer(self.endpoints)
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.mav = mav2.MAVLink(self._writer, srcSystem=self.system_id,
                                srcComponent=self.component_id)
        # MAVLink 2 signing (archytas.mavlink_security): with a key everything sent is signed;
        # state-changing messages need a valid signature unless ``allow_unsigned`` (the explicit
        # opt-out); without a key and without the opt-out they are all refused
        self.auth = CommandAuthenticator(signing_key, require_signing=not allow_unsigned,
                                         answer_refused=True)
        self._key = signing_key
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp())
            self.mav.signing.sign_outgoing = True
        self._rx = self.new_parser()  # datagrams; a TCP connection gets its own (inbound)
        self.on_command = on_command  # COMMAND_* -> the MAV_RESULT to acknowledge
        self.params = params
        self.plane = plane
        self.on_param_set = on_param_set
        self.pos_rate_hz = pos_rate_hz
        self.local_rate_hz = local_rate_hz
        self.status_rate_hz = status_rate_hz
        self.start_gps_s = float(start_gps_s)  # sim time 0 in GPS seconds
        self.leap_s = int(leap_s)  # GPS - UTC [s]; the node updates it from RXM-RAWX
        self._rates = {"hb": 1.0, "pos": pos_rate_hz, "local": local_rate_hz,
                       "est": status_rate_hz, "vib": vibration_rate_hz}
        self._slots = {k: _Slots(r) for k, r in self._rates.items()}
        # per-message schedules: the added GCS messages, and any a GCS set an interval for;
        # ``_custom``: GCS-set rates (0 = off)
        self._streams = {n: _Slots(r) for n, r in gcs.DEFAULT_RATES_HZ.items()}
        self._custom: dict[str, float] = {}
        self._next_due_s = -math.inf  # nothing is due before this sim time (tick's fast exit)
        self.counts: dict[str, int] = {}
        self.inbound = Inbound(self)
        self.gcs = GcsLink()  # MAV_TYPE_GCS heartbeats (mavlink.gcs_link)
        self.rx_counts = self.inbound.rx_counts
        self._fast = {"GLOBAL_POSITION_INT": FastPacker(mav2.MAVLink_global_position_int_message),
                      "ATTITUDE": FastPacker(mav2.MAVLink_attitude_message)}
        self.heights = gcs.Heights()
        self.home: gcs.Home | None = None
        self._had_fix = False  # a real solution has been output (position messages may go)
        self._src: tuple = (None, None, None)  # (sim_t_s, out, status) of the last tick
        self._last_gps: tuple[float, GpsRaw] | None = None
        self._geo_of: tuple = (None, None)
        self._warned_heights = False
        self._rtcm_seq = 0  # GPS_RTCM_DATA's 5-bit sequence id (send_rtcm)
        self.rtcm_too_long = 0

    def new_parser(self):
        """A pymavlink parser for what GCSs send, with the signature check when keyed."""
        from archytas.mavlink_security import harden, signing_timestamp

        rx = mav2.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        rx.robust_parsing = True
        if self._key is not None:
            harden(rx)  # pymavlink 2.4.50 records a forged timestamp before checking it
            rx.signing.secret_key = self._key
            rx.signing.link_id = 0
            rx.signing.timestamp = max(rx.signing.timestamp, signing_timestamp())
            rx.signing.allow_unsigned_callback = self.auth.allow_unsigned
        return rx

    # ------------------------------------------------------------------ sending
    def _send(self, msg) -> None:
        self.mav.send(msg)
        name = msg.get_type()
        self.counts[name] = self.counts.get(name, 0) + 1

    def _send_fast(self, name: str, *args) -> None:
        """``_send(self.mav.<name>_encode(*args))`` by ``FastPacker`` (unless signing is on)."""
        mav = self.mav
        if not _FAST_OK or mav.signing.sign_outgoing:
            self._send(getattr(mav, name.lower() + "_encode")(*args))
            return
        buf = self._fast[name].frame(mav, *args)
        self._writer.write(buf)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        self.counts[name] = self.counts.get(name, 0) + 1

    def _update_next_due(self) -> None:
        """The earliest sim time at which a slot can be taken (-inf: one never sent)."""
        nxt = math.inf
        for sched in (*self._slots.values(), *self._streams.values()):
            nxt = min(nxt, sched.next_due_s())
        self._next_due_s = nxt

    def tick(self, sim_t_s: float, out, status, clock: bool = False) -> None:
        """Send whatever is due at ``sim_t_s``: called at every newest IMU sample, and with
        ``clock`` at the bench clock while the CAN stream is silent or sparse (its slots only:
        ``_Slots``).

        ``out`` (PredictedOutput | None) and ``status`` (NavStatus) may be given as values or as
        zero-argument callables; callables are called only when a message needs them."""
        self._src = (sim_t_s, out, status)
        if sim_t_s < self._next_due_s:
            return
        ms = _clamp_int(sim_t_s * 1000.0, 0, 2**32 - 1)
        cache: dict[str, object] = {}

        def st():
            if "st" not in cache:
                cache["st"] = _value(status)
            return cache["st"]

        def o():
            if "o" not in cache:
                cache["o"] = _value(out)
                self._latch_fix(cache["o"])
            return cache["o"]

        custom = self._custom
        for group, names in GROUPS.items():
            if group != "hb" and o() is None:
                break
            if not self._slots[group].take(sim_t_s, clock):
                continue
            for name in names:
                if name not in custom:
                    self._produce(name, sim_t_s, ms, o if group != "hb" else None, st)
        for name, sched in self._streams.items():
            if sched.take(sim_t_s, clock):
                self._produce(name, sim_t_s, ms, o, st)
        self._update_next_due()

    def _latch_fix(self, o) -> None:
        if not self._had_fix and o is not None and "initialising" not in o.horizon.flags:
            self._had_fix = True

    def _produce(self, name: str, t: float, ms: int, o, st) -> bool:
        """Send ``name`` now from the output / status getters; False when it has no content yet
        (no solution, no home, no GNSS epoch)."""
        if name == "HEARTBEAT":
            self._heartbeat(st())
        elif name == "SYS_STATUS":
            self._sys_status(st())
        elif name == "SYSTEM_TIME":
            self._system_time(t, ms)
        elif name == "EXTENDED_SYS_STATE":
            self._send(gcs.extended_sys_state(self.mav))
        elif name == "AUTOPILOT_VERSION":
            self._send(gcs.autopilot_version(self.mav))
        elif name == "HOME_POSITION":
            if self.home is None:
                return False
            self._send(gcs.home_position(self.mav, self.home, _clamp_int(t * 1e6, 0, 2**63 - 1)))
        elif name in ("GPS_RAW_INT", "GPS2_RAW"):
            if self._last_gps is None:
                return False
            self._gps_messages(*self._last_gps, only=name)
        elif name == "VIBRATION":
            self._vibration(t, st())
        else:
            out = o() if o is not None else None
            if out is None or (name in _NEEDS_FIX and not self._had_fix):
                return False
            if name == "GLOBAL_POSITION_INT":
                self._global_position(ms, out)
            elif name == "ATTITUDE":
                self._attitude(ms, out)
            elif name == "LOCAL_POSITION_NED":
                self._local_position(ms, out)
            elif name == "LOCAL_POSITION_NED_COV":
                self._local_position_cov(t, out)
            elif name == "ESTIMATOR_STATUS":
                self._estimator_status(t, out, st())
            elif name == "VFR_HUD":
                self._vfr_hud(out)
            elif name == "ALTITUDE":
                self._altitude(t, out)
            else:
                return False
        return True

    # ------------------------------------------------------------------ requests (inbound)
    def _request_getters(self):
        t, out, status = self._src
        if t is None:
            return None
        cache: dict[str, object] = {}

        def o():
            if "o" not in cache:
                cache["o"] = _value(out)
                self._latch_fix(cache["o"])
            return cache["o"]

        return t, o, lambda: _value(status)

    def can_send_now(self, name: str) -> bool:
        if name in ("AUTOPILOT_VERSION", "EXTENDED_SYS_STATE"):
            return True
        if name == "HOME_POSITION":
            return self.home is not None
        if name in ("GPS_RAW_INT", "GPS2_RAW"):
            return self._last_gps is not None
        g = self._request_getters()
        if g is None:
            return False
        if name in ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "VIBRATION"):
            return True
        out = g[1]()
        return out is not None and (name not in _NEEDS_FIX or self._had_fix)

    def send_now(self, name: str) -> bool:
        """One ``name`` at once (REQUEST_MESSAGE), from the last tick's sources."""
        g = self._request_getters()
        if g is None:
            t, o, st = (0.0, (lambda: None), (lambda: None))
        else:
            t, o, st = g
        return self._produce(name, t, _clamp_int(t * 1000.0, 0, UINT32_MAX), o, st)

    def set_rate(self, name: str, rate_hz: float | None) -> None:
        """SET_MESSAGE_INTERVAL: ``rate_hz`` (0 = off) or None (the default back)."""
        if rate_hz is None:
            self._custom.pop(name, None)
            if name in gcs.DEFAULT_RATES_HZ:
                self._streams[name] = _Slots(gcs.DEFAULT_RATES_HZ[name])
            else:
                self._streams.pop(name, None)
        else:
            self._custom[name] = rate_hz
            if rate_hz > 0:
                self._streams[name] = _Slots(rate_hz)
            else:
                self._streams.pop(name, None)
        self._next_due_s = -math.inf

    def default_rate_hz(self, name: str) -> float:
        """The rate ``name`` has when no GCS set one (0: not scheduled)."""
        if name in _GROUP_OF:
            return self._rates[_GROUP_OF[name]]
        return gcs.DEFAULT_RATES_HZ.get(name, 0.0)

    def interval_us(self, name: str) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 off, 0 not sent on a schedule."""
        if name in self._custom:
            r = self._custom[name]
        elif name in _GROUP_OF:
            r = self._rates[_GROUP_OF[name]]
        elif name in gcs.DEFAULT_RATES_HZ:
            r = gcs.DEFAULT_RATES_HZ[name]
        else:
            return 0
        return -1 if r <= 0 else _clamp_int(1e6 / r, 0, 2**31 - 1)

    def params_value(self, param_id: str) -> float:
        return self.params.get(param_id) if param_id in self.params.ids() else 0.0

    # ------------------------------------------------------------------ messages
    # ------------------------------------------------------------------ parameters, commands
    def param_value(self, param_id: str) -> None:
        spec = self.params.spec(param_id)
        self._send(self.mav.param_value_encode(
            param_id.encode(), self.params.get(param_id), spec.mav_type, len(self.params),
            self.params.index(param_id)))

    def command_ack(self, m, result: int) -> None:
        self._send(self.mav.command_ack_encode(int(m.command) & 0xFFFF, int(result), 0, 0,
                                              m.get_srcSystem(), m.get_srcComponent()))

    def poll(self) -> list[tuple[str, float]]:
        """Read what GCSs sent and answer it (``inbound``).  Returns parameters changed."""
        return self.inbound.poll()

    def send_rtcm(self, frame: bytes) -> bool:
        """One RTCM 3 frame as GPS_RTCM_DATA (``nav_computer.mavlink.rtcm_inject``): one message,
        or up to four fragments under the next sequence id.  False (counted) for a frame too long
        for four fragments."""
        try:
            parts = rtcm_inject.fragments(frame, self._rtcm_seq)
        except rtcm_inject.RtcmTooLong:
            self.rtcm_too_long += 1
            return False
        self._rtcm_seq = (self._rtcm_seq + 1) % rtcm_inject.SEQUENCE_MOD
        for flags, n, data in parts:
            self._send(self.mav.gps_rtcm_data_encode(flags, n, data))
        return True

    def send_status_now(self, status) -> None:
        """HEARTBEAT + SYS_STATUS at once (a health change is not held back to the 1 Hz slot)."""
        st = _value(status)
        self._heartbeat(st)
        self._sys_status(st)

    def link_report(self) -> list[dict]:
        return [e.report() for e in self.endpoints]

    def gcs_report(self) -> dict:
        """What the ground stations did: handler errors, rates they set, home, heights."""
        return {"handler_errors": dict(self.inbound.errors),
                "last_handler_error": self.inbound.last_error,
                "rates_set_hz": dict(self._custom), "home_set": self.home is not None,
                "heights": self.heights.source, "heights_error": self.heights.error,
                "rtcm_frames_too_long": self.rtcm_too_long, **self.gcs.report()}

    def close(self) -> None:
        for e in self.endpoints:
            e.close()

