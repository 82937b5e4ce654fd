"""MAVLink 2 output of the navigation computer, as a ground station expects it from an autopilot.

Sent over UDP to every configured endpoint (pymavlink connection strings, loopback only):
``udpout:HOST:PORT`` sends to HOST:PORT (and reads the replies arriving on the same socket);
``udpin:HOST:PORT`` / ``udp:HOST:PORT`` listens on HOST:PORT and sends to whoever spoke last.
System 1, component 1 (MAV_COMP_ID_AUTOPILOT1).  Encoding by pymavlink's generated MAVLink 2
``common`` dialect; ``mavutil`` is not imported (its import sets environment variables).

Rates are in SIM time (``sim_t_s`` = seconds since the scenario start; ``time_boot_ms`` = that in
ms), so in fast mode the messages go out faster than wall time:

| message | rate (sim time) | content |
| --- | --- | --- |
| HEARTBEAT | 1 Hz | MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_GENERIC, custom_mode = nav mode, system_status from health |
| SYS_STATUS | 1 Hz | present / enabled / health bits for 3D gyro, 3D accel, GPS, AHRS; comm errors and drop rate |
| SYSTEM_TIME | 1 Hz | time_unix_usec from the GPS time of the newest IMU sample (GPS - leap seconds + 1980-01-06), time_boot_ms = sim time |
| GPS_RAW_INT | each GNSS epoch | fix type 3D or DGPS, satellites, eph/epv = HDOP/VDOP x 100, h_acc/v_acc |
| GPS2_RAW | each GNSS epoch | the same fix, plus dgps_numch (satellites corrected) and dgps_age (ms; UINT32_MAX before any correction) |
| NAMED_VALUE_INT | each GNSS epoch | ``SATS_USED`` (fused by the estimator), ``SATS_EXCL`` (excluded by integrity) |
| GLOBAL_POSITION_INT, ATTITUDE | ``pos_rate_hz`` (50) | output predicted to the newest IMU sample |
| LOCAL_POSITION_NED | ``local_rate_hz`` (10) | NED relative to the scenario origin |
| LOCAL_POSITION_NED_COV | ``local_rate_hz`` (10) | the same, MAV_ESTIMATOR_TYPE_GPS_INS, with the horizon solution's position / velocity covariance rotated to NED (upper triangle of the 9x9; the acceleration rows, not estimated, NaN) |
| ESTIMATOR_STATUS | ``status_rate_hz`` (5) | flags, test ratios, horizontal / vertical accuracy (1 sigma); an integrity alarm clears the absolute-position bits of its axis |
| NAMED_VALUE_FLOAT | ``status_rate_hz`` (5) | ``HPL``, ``VPL``: the protection levels the alarm uses (m; inf = not available; ``nav_computer.integrity``) |
| VIBRATION | ``vibration_rate_hz`` (2) | per-axis accelerometer vibration metric (m/s^2, high-passed sigma, ``imu_checks``), clipping_0 = accel saturated samples; NAMED_VALUE_FLOAT ``GYRO_VIBE`` = the largest gyro axis metric (rad/s) |
| STATUSTEXT | on every mode change | DGPS lost / regained, coasting / regained, satellite excluded / readmitted, integrity alarm / cleared |
| PARAM_VALUE | on request | PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET |

The ENU -> NED conversion of the bench happens here and only here (``archytas.frames.enu_to_ned``).

Sequence numbers: one pymavlink encoder packs each message once and the same bytes go to every
endpoint, so every link sees one counter incrementing by one per message (an endpoint that has
no peer yet, a ``udpin`` before the GCS spoke, skips messages and counts them in ``unsent``).  A
gap a GCS sees is therefore a datagram lost between the sockets: ``send_errors`` here, or the
receiver's socket buffer overflowing (the kernel's ``Udp: RcvbufErrors``) when it reads slower
than fast mode sends.  Each socket asks for ``SOCKET_BUFFER_BYTES`` of send and receive buffer
(the kernel caps it at ``net.core.wmem_max`` / ``rmem_max``; the granted sizes are in ``report()``).

Cost: ``tick`` is called at every IMU sample but returns at once unless a message is due; the
output and the status it sends are computed only then (callables), so packing runs at the
message rates only.
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mav2

from archytas.frames import enu_to_ned as _enu_to_ned_array


def enu_to_ned(v_enu) -> tuple[float, float, float]:
    """``archytas.frames.enu_to_ned`` for one 3-vector, as floats (north, east, down)."""
    e, n, u = (float(x) for x in v_enu)
    return (n, e, -u)


assert enu_to_ned((1.0, 2.0, 3.0)) == tuple(_enu_to_ned_array((1.0, 2.0, 3.0)).tolist())
from nav_computer.horizon import PredictedOutput
from nav_computer.output import TangentPlane, ecef_to_geodetic_scalar
from nav_computer.params import ParamStore

SYSTEM_ID = 1
COMPONENT_ID = mav2.MAV_COMP_ID_AUTOPILOT1
DEFAULT_PORT = 14550
SOCKET_BUFFER_BYTES = 4 << 20
GPS_UNIX_OFFSET_S = 315_964_800  # 1980-01-06T00:00:00Z in Unix seconds
DEFAULT_LEAP_S = 18  # GPS - UTC since 2017-01-01 (until a receiver says otherwise)
UINT32_MAX = 2**32 - 1
MODES = ("init", "dgps", "standalone", "coasting")  # HEARTBEAT custom_mode = index

SENSORS = (
    mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav2.MAV_SYS_STATUS_SENSOR_GPS
    | mav2.MAV_SYS_STATUS_AHRS
    | mav2.MAV_SYS_STATUS_SENSOR_3D_MAG  # the IMU's heading reference
)


def default_endpoints(env: dict[str, str]) -> list[str]:
    port = env.get("ARCHYTAS_MAVLINK_PORT") or str(DEFAULT_PORT)
    return [f"udpout:127.0.0.1:{int(port)}"]


def parse_endpoint(spec: str) -> tuple[str, str, int]:
    """``udpout:HOST:PORT`` | ``udpin:HOST:PORT`` | ``udp:HOST:PORT`` -> (kind, host, port);
    refuses anything off loopback (the bench never talks off this host)."""
    kind, _, rest = spec.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "udp":
        kind = "udpin"
    if kind not in ("udpout", "udpin") or not host or not port.isdigit():
        raise ValueError(f"MAVLink endpoint {spec!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    if not (host.startswith("127.") or host == "localhost"):
        raise ValueError(f"MAVLink endpoint {spec!r} is not on loopback (use 127.0.0.1)")
    return kind, host, int(port)


class UdpEndpoint:
    """One pymavlink-style UDP endpoint; non-blocking."""

    def __init__(self, spec: str):
        self.spec = spec
        self.kind, host, port = parse_endpoint(spec)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if self.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("127.0.0.1", 0))
            self.peer = (host, port)
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER_BYTES)
            except OSError:
                pass
        self.sndbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF)
        self.rcvbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.sent = 0
        self.send_errors = 0
        self.unsent = 0  # no peer yet

    def send(self, buf: bytes) -> None:
        if self.peer is None:
            self.unsent += 1
            return
        try:
            self.sock.sendto(buf, self.peer)
            self.sent += 1
        except OSError:  # nobody listening (ICMP refused), buffer full: a GCS may come later
            self.send_errors += 1

    def recv_all(self) -> list[bytes]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if self.kind == "udpin":
                self.peer = addr
            out.append(data)
        return out

    def close(self) -> None:
        self.sock.close()


@dataclass(frozen=True)
class NavStatus:
    """What the node knows about its own health, for HEARTBEAT / SYS_STATUS / ESTIMATOR_STATUS."""

    mode: str  # one of MODES
    imu_healthy: bool
    gps_healthy: bool
    ahrs_healthy: bool
    comm_errors: int = 0
    drop_rate: float = 0.0  # fraction of frames rejected, recent
    pr_test_ratio_max: float = 0.0  # largest pseudorange test ratio of the last epoch
    sat_excluded: bool = False
    # wire / sensor health (issue 7: every degraded state flagged, cleared on recovery)
    accel_healthy: bool | None = None  # None: as imu_healthy
    gyro_healthy: bool | None = None
    imu_lost: bool = False  # no IMU sample for > imu_lost_after_s (sim)
    gnss_lost: bool = False  # no rover epoch for > 1.5 epoch intervals
    dgps_stale: bool = False  # corrections older than dgps_max_age_s (after some were received)
    mag_healthy: bool | None = None  # heading reference (MAV_SYS_STATUS_SENSOR_3D_MAG)
    # vibration metrics (nav_computer.estimators.checks.imu: high-passed per-axis sigma)
    vibration_accel_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_gyro_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_high: bool = False
    accel_clipping: int = 0  # samples with the accelerometer saturated
    # protection levels (nav_computer.integrity; NaN: not computed yet, inf: not available) and
    # the alarm per axis (PL over the operation's alert limit)
    hpl_m: float = math.nan
    vpl_m: float = math.nan
    hpl_alarm: bool = False
    vpl_alarm: bool = False


@dataclass(frozen=True)
class GpsRaw:
    """One GNSS epoch as GPS_RAW_INT / GPS2_RAW / NAMED_VALUE_INT carry it."""

    fix_type: int  # GPS_FIX_TYPE_*
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_ellipsoid_m: float
    hdop: float
    vdop: float
    ground_speed_mps: float
    cog_deg: float
    satellites: int
    h_acc_m: float
    v_acc_m: float
    vel_acc_mps: float
    dgps_numch: int = 0  # satellites whose pseudorange carried a DGPS correction
    dgps_age_s: float | None = None  # age of the newest corrections (None: never received)
    sats_used: int = 0  # fused by the estimator at this epoch
    sats_excluded: int = 0  # excluded by the integrity checks


def estimator_flags(st: NavStatus) -> int:
    """ESTIMATOR_STATUS.flags from the node's health (PX4 EKF2's meaning of the bits):
    attitude / velocity / relative position while the INS runs on a live IMU; the absolute
    position bits only with a GNSS fix fused (dgps / standalone, rover epochs arriving);
    ``PRED_POS_HORIZ_REL`` alone (no ``POS_HORIZ_ABS``) while coasting on the INS;
    ``GPS_GLITCH`` while a satellite is excluded; ``ACCEL_ERROR`` when the IMU stream is lost
    or its status is bad (the solution then coasts on the last sample).  The flags are the
    estimator's health (PX4's meaning); an operation's integrity availability (a protection
    level over its alert limit) is announced apart: STATUSTEXT, NAMED_VALUE_FLOAT HPL / VPL and
    the nav csv's flags, so a level near the limit does not make the estimate look unhealthy."""
    flags = 0
    imu_ok = st.imu_healthy and not st.imu_lost
    if st.ahrs_healthy and imu_ok and st.gyro_healthy is not False:
        flags |= (mav2.ESTIMATOR_ATTITUDE | mav2.ESTIMATOR_VELOCITY_HORIZ
                  | mav2.ESTIMATOR_VELOCITY_VERT | mav2.ESTIMATOR_POS_HORIZ_REL
                  | mav2.ESTIMATOR_PRED_POS_HORIZ_REL)
        if st.mode in ("dgps", "standalone") and not st.gnss_lost:
            flags |= (mav2.ESTIMATOR_POS_HORIZ_ABS | mav2.ESTIMATOR_PRED_POS_HORIZ_ABS
                      | mav2.ESTIMATOR_POS_VERT_ABS)
    if st.sat_excluded:
        flags |= mav2.ESTIMATOR_GPS_GLITCH
    if not imu_ok or st.accel_healthy is False:
        flags |= mav2.ESTIMATOR_ACCEL_ERROR
    return flags


class _Writer:
    def __init__(self, endpoints: list[UdpEndpoint]):
        self.endpoints = endpoints

    def write(self, buf: bytes) -> None:
        for e in self.endpoints:
            e.send(buf)


def _due(t_s: float, last_slot: int | None, rate_hz: float) -> tuple[bool, int]:
    slot = math.floor(t_s * rate_hz + 1e-6)
    return (last_slot is None or slot > last_slot), slot


def _clamp_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return hi
    return max(lo, min(hi, int(round(x))))


class FastPacker:
    """MAVLink 2 framing of one message type without pymavlink's per-message objects, for the
    50 Hz messages (GLOBAL_POSITION_INT, ATTITUDE): the same bytes as pymavlink's
    ``MAVLink.send(msg_encode(...))`` (payload by the dialect's own ``struct`` in wire order,
    trailing zeros stripped, header, CRC-16/MCRF4XX with the message's CRC extra, by pymavlink's
    ``x25crc``) and the same bookkeeping (seq, packet and byte totals).  Golden test:
    tests/nav_process/test_mavlink_fastpack.py (byte-identical to pymavlink, parsed by it)."""

    def __init__(self, msg_cls):
        if any(msg_cls.array_lengths) or "char" in "".join(getattr(msg_cls, "fieldtypes", [])):
            raise ValueError(f"{msg_cls.msgname}: arrays / strings are not fast-packed")
        self.name = msg_cls.msgname
        self.msg_id = msg_cls.id
        self.crc_extra = bytes([msg_cls.crc_extra])
        self.payload = msg_cls.unpacker  # struct.Struct of the wire order
        self.order = tuple(msg_cls.fieldnames.index(f) for f in msg_cls.ordered_fieldnames)
        self._hdr = struct.Struct("<BBBBBBBHB")

    def frame(self, mav, *args) -> bytes:
        """The frame of ``msg_encode(*args)`` (arguments in the encode order) at ``mav.seq``."""
        payload = self.payload.pack(*[args[i] for i in self.order])
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        head = self._hdr.pack(0xFD, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                              self.msg_id & 0xFFFF, self.msg_id >> 16)
        body = head[1:] + payload[:plen]
        crc = mav2.x25crc(body)
        crc.accumulate(self.crc_extra)
        return head + payload[:plen] + struct.pack("<H", crc.crc)


_FAST_OK = float(mav2.WIRE_PROTOCOL_VERSION) == 2.0
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_UPPER9 = np.triu_indices(9)


def ned_covariance_upper(sol) -> list[float]:
    """LOCAL_POSITION_NED_COV.covariance: row-major upper triangle (45) of the 9x9 covariance of
    (x, y, z, vx, vy, vz, ax, ay, az) NED, from a NavSolution's ENU blocks (P_ned = T P_enu T',
    T the ENU -> NED permutation with the sign of up); acceleration is not estimated: NaN."""
    full = np.full((9, 9), np.nan)
    pp = np.asarray(sol.pos_cov_enu_m2, float)
    vv = np.asarray(sol.vel_cov_enu_m2ps2, float)
    pv = getattr(sol, "pos_vel_cov_enu_m2ps", None)
    pv = np.zeros((3, 3)) if pv is None else np.asarray(pv, float)
    t = _ENU_TO_NED
    full[:3, :3] = t @ pp @ t.T
    full[3:6, 3:6] = t @ vv @ t.T
    full[:3, 3:6] = t @ pv @ t.T
    full[3:6, :3] = full[:3, 3:6].T
    return full[_UPPER9].tolist()


class MavlinkOut:
    """Schedules and sends the message set above; answers the parameter protocol."""

    def __init__(self, endpoints: list[str], params: ParamStore, plane: TangentPlane,
                 on_param_set: Callable[[str, float], None] | None = None,
                 pos_rate_hz: float = 50.0, local_rate_hz: float = 10.0,
                 status_rate_hz: float = 5.0, start_gps_s: float = 0.0,
                 leap_s: int = DEFAULT_LEAP_S, signing_key: bytes | None = None,
                 on_command: Callable[[object], int] | None = None,
                 vibration_rate_hz: float = 2.0):
        from archytas.mavlink_security import CommandAuthenticator, harden, signing_timestamp

        self.endpoints = [UdpEndpoint(s) for s in endpoints]
        self._writer = _Writer(self.endpoints)
        self.mav = mav2.MAVLink(self._writer, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        self._rx = mav2.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
        self._rx.robust_parsing = True
        # MAVLink 2 signing (archytas.mavlink_security): with a key everything sent is signed and
        # PARAM_SET / COMMAND_LONG / COMMAND_INT are accepted only with a valid signature
        # (the others reach ``check()`` only to be answered COMMAND_ACK DENIED -- MAVLink's
        # answer to a refused command -- and are counted in ``auth``; never executed)
        self.auth = CommandAuthenticator(signing_key, answer_refused=True)
        if signing_key is not None:
            harden(self._rx)  # pymavlink 2.4.50 records a forged timestamp before checking it
            for m in (self.mav, self._rx):
                m.signing.secret_key = signing_key
                m.signing.link_id = 0
                m.signing.timestamp = max(m.signing.timestamp, signing_timestamp())
                m.signing.allow_unsigned_callback = self.auth.allow_unsigned
            self.mav.signing.sign_outgoing = True
        # COMMAND_LONG / COMMAND_INT handler: returns the MAV_RESULT to acknowledge
        self.on_command = on_command
        self.params = params
        self.plane = plane
        self.on_param_set = on_param_set
        self.pos_rate_hz = pos_rate_hz
        self.local_rate_hz = local_rate_hz
        self.status_rate_hz = status_rate_hz
        self.start_gps_s = float(start_gps_s)  # sim time 0 in GPS seconds
        self.leap_s = int(leap_s)  # GPS - UTC [s]; the node updates it from RXM-RAWX
        self._slots: dict[str, int | None] = {"hb": None, "sys": None, "pos": None, "local": None,
                                              "est": None, "vib": None}
        self._rates = {"hb": 1.0, "pos": pos_rate_hz, "local": local_rate_hz,
                       "est": status_rate_hz, "vib": vibration_rate_hz}
        self._next_due_s = -math.inf  # nothing is due before this sim time (tick's fast exit)
        self.counts: dict[str, int] = {}
        self.rx_counts: dict[str, int] = {}
        self._fast = {"GLOBAL_POSITION_INT": FastPacker(mav2.MAVLink_global_position_int_message),
                      "ATTITUDE": FastPacker(mav2.MAVLink_attitude_message)}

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
        """The earliest sim time at which a slot can change (1e-9 s margin below it)."""
        nxt = math.inf
        for k, rate in self._rates.items():
            last = self._slots[k]
            if last is None:
                return  # something was never sent: check at every tick
            nxt = min(nxt, (last + 1 - 1e-6) / rate - 1e-9)
        self._next_due_s = nxt

    def tick(self, sim_t_s: float, out, status) -> None:
        """Send whatever is due at ``sim_t_s`` (called at every newest IMU sample).

        ``out`` (PredictedOutput | None) and ``status`` (NavStatus) may be given as values or as
        zero-argument callables; callables are called only when a message needs them."""
        if sim_t_s < self._next_due_s:
            return
        ms = _clamp_int(sim_t_s * 1000.0, 0, 2**32 - 1)
        st = None
        due, slot = _due(sim_t_s, self._slots["hb"], 1.0)
        if due:
            self._slots["hb"] = slot
            st = status() if callable(status) else status
            self._heartbeat(st)
            self._sys_status(st)
            self._system_time(sim_t_s, ms)
        o = out() if callable(out) else out
        if o is None:
            return
        due, slot = _due(sim_t_s, self._slots["pos"], self.pos_rate_hz)
        if due:
            self._slots["pos"] = slot
            self._global_position(ms, o)
            self._attitude(ms, o)
        due, slot = _due(sim_t_s, self._slots["local"], self.local_rate_hz)
        if due:
            self._slots["local"] = slot
            self._local_position(ms, o)
            self._local_position_cov(sim_t_s, o)
        due, slot = _due(sim_t_s, self._slots["est"], self.status_rate_hz)
        if due:
            self._slots["est"] = slot
            if st is None:
                st = status() if callable(status) else status
            self._estimator_status(sim_t_s, o, st)
        due, slot = _due(sim_t_s, self._slots["vib"], self._rates["vib"])
        if due:
            self._slots["vib"] = slot
            if st is None:
                st = status() if callable(status) else status
            self._vibration(sim_t_s, st)
        self._update_next_due()

    def _vibration(self, sim_t_s: float, st: NavStatus) -> None:
        va = st.vibration_accel_mps2
        self._send(self.mav.vibration_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), float(va[0]), float(va[1]), float(va[2]),
            _clamp_int(st.accel_clipping, 0, UINT32_MAX), 0, 0))
        self._send(self.mav.named_value_float_encode(
            _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX), b"GYRO_VIBE",
            float(max(st.vibration_gyro_radps))))

    def _system_time(self, sim_t_s: float, ms: int) -> None:
        unix_s = self.start_gps_s + sim_t_s - self.leap_s + GPS_UNIX_OFFSET_S
        self._send(self.mav.system_time_encode(_clamp_int(unix_s * 1e6, 0, 2**64 - 1), ms))

    def _heartbeat(self, st: NavStatus) -> None:
        if st.mode == "init":
            state = mav2.MAV_STATE_BOOT
        elif st.mode == "coasting" or st.imu_lost or not (st.imu_healthy and st.ahrs_healthy):
            state = mav2.MAV_STATE_CRITICAL
        else:
            state = mav2.MAV_STATE_ACTIVE
        self._send(self.mav.heartbeat_encode(
            mav2.MAV_TYPE_FIXED_WING, mav2.MAV_AUTOPILOT_GENERIC,
            mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES.index(st.mode), state))

    def _sys_status(self, st: NavStatus) -> None:
        health = 0
        imu_ok = st.imu_healthy and not st.imu_lost
        if imu_ok and (st.gyro_healthy is None or st.gyro_healthy):
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
        if imu_ok and (st.accel_healthy is None or st.accel_healthy):
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        if st.gps_healthy and not st.gnss_lost:
            health |= mav2.MAV_SYS_STATUS_SENSOR_GPS
        if st.ahrs_healthy and imu_ok and st.gyro_healthy is not False:
            health |= mav2.MAV_SYS_STATUS_AHRS
        if st.mag_healthy is None or st.mag_healthy:
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
        self._send(self.mav.sys_status_encode(
            SENSORS, SENSORS, health, 0, 65535, -1, -1,
            _clamp_int(st.drop_rate * 10000.0, 0, 10000), _clamp_int(st.comm_errors, 0, 65535),
            0, 0, 0, 0))

    def _global_position(self, ms: int, out: PredictedOutput) -> None:
        lat, lon, alt = ecef_to_geodetic_scalar(*self.plane.pos_ecef(out.pos_enu_m).tolist())
        v_ned = enu_to_ned(out.vel_enu_mps)  # the one ENU -> NED conversion (velocity)
        rel = out.pos_enu_m[2]
        self._send_fast(
            "GLOBAL_POSITION_INT",
            ms, _clamp_int(math.degrees(float(lat)) * 1e7, -900000000, 900000000),
            _clamp_int(math.degrees(float(lon)) * 1e7, -1800000000, 1800000000),
            _clamp_int(float(alt) * 1000.0, -2**31, 2**31 - 1),  # WGS-84 height (no geoid model)
            _clamp_int(rel * 1000.0, -2**31, 2**31 - 1),
            _clamp_int(v_ned[0] * 100.0, -32768, 32767), _clamp_int(v_ned[1] * 100.0, -32768, 32767),
            _clamp_int(v_ned[2] * 100.0, -32768, 32767),
            _clamp_int(math.degrees(out.yaw_rad) % 360.0 * 100.0, 0, 35999))

    def _attitude(self, ms: int, out: PredictedOutput) -> None:
        g = out.gyro_body_radps
        yaw = out.yaw_rad if out.yaw_rad <= math.pi else out.yaw_rad - 2.0 * math.pi
        self._send_fast("ATTITUDE", ms, float(out.roll_rad), float(out.pitch_rad), float(yaw),
                        float(g[0]), float(g[1]), float(g[2]))

    def _local_position(self, ms: int, out: PredictedOutput) -> None:
        p = enu_to_ned(out.pos_enu_m)
        v = enu_to_ned(out.vel_enu_mps)
        self._send(self.mav.local_position_ned_encode(ms, *p, *v))

    def _local_position_cov(self, sim_t_s: float, out: PredictedOutput) -> None:
        p = enu_to_ned(out.pos_enu_m)
        v = enu_to_ned(out.vel_enu_mps)
        self._send(self.mav.local_position_ned_cov_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), mav2.MAV_ESTIMATOR_TYPE_GPS_INS,
            *p, *v, 0.0, 0.0, 0.0,
            ned_covariance_upper(out.horizon)))

    def _estimator_status(self, sim_t_s: float, out: PredictedOutput, st: NavStatus) -> None:
        cov = np.asarray(out.horizon.pos_cov_enu_m2, float)
        h_acc = math.sqrt(max(0.0, cov[0, 0] + cov[1, 1]))
        v_acc = math.sqrt(max(0.0, cov[2, 2]))
        flags = estimator_flags(st)
        r = float(st.pr_test_ratio_max)
        self._send(self.mav.estimator_status_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), flags, 0.0, r, r, 0.0, 0.0, 0.0, h_acc, v_acc))
        if not (math.isnan(st.hpl_m) and math.isnan(st.vpl_m)):
            # no standard MAVLink field carries a protection level (ESTIMATOR_STATUS's
            # pos_*_accuracy are 1-sigma): NAMED_VALUE_FLOAT, inf = not available
            ms = _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX)
            self._send(self.mav.named_value_float_encode(ms, b"HPL", float(st.hpl_m)))
            self._send(self.mav.named_value_float_encode(ms, b"VPL", float(st.vpl_m)))

    def gps_raw(self, sim_t_s: float, g: GpsRaw) -> None:
        """GPS_RAW_INT, GPS2_RAW and the NAMED_VALUE_INTs, called at every GNSS epoch."""
        t_us = _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1)
        lat = _clamp_int(g.lat_deg * 1e7, -900000000, 900000000)
        lon = _clamp_int(g.lon_deg * 1e7, -1800000000, 1800000000)
        alt = _clamp_int(g.alt_msl_m * 1000.0, -2**31, 2**31 - 1)
        eph = _clamp_int(g.hdop * 100.0, 0, 65534)
        epv = _clamp_int(g.vdop * 100.0, 0, 65534)
        vel = _clamp_int(g.ground_speed_mps * 100.0, 0, 65534)
        cog = _clamp_int((g.cog_deg % 360.0) * 100.0, 0, 35999)
        sats = _clamp_int(g.satellites, 0, 254)
        alt_e = _clamp_int(g.alt_ellipsoid_m * 1000.0, -2**31, 2**31 - 1)
        h_acc = _clamp_int(g.h_acc_m * 1000.0, 0, UINT32_MAX)
        v_acc = _clamp_int(g.v_acc_m * 1000.0, 0, UINT32_MAX)
        vel_acc = _clamp_int(g.vel_acc_mps * 1000.0, 0, UINT32_MAX)
        self._send(self.mav.gps_raw_int_encode(t_us, g.fix_type, lat, lon, alt, eph, epv, vel, cog,
                                               sats, alt_e, h_acc, v_acc, vel_acc, 0, 0))
        age_ms = UINT32_MAX if g.dgps_age_s is None else _clamp_int(
            max(0.0, g.dgps_age_s) * 1000.0, 0, UINT32_MAX)
        self._send(self.mav.gps2_raw_encode(t_us, g.fix_type, lat, lon, alt, eph, epv, vel, cog,
                                            sats, _clamp_int(g.dgps_numch, 0, 255), age_ms, 0,
                                            alt_e, h_acc, v_acc, vel_acc, 0))
        ms = _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX)
        self._send(self.mav.named_value_int_encode(ms, b"SATS_USED", int(g.sats_used)))
        self._send(self.mav.named_value_int_encode(ms, b"SATS_EXCL", int(g.sats_excluded)))

    def statustext(self, severity: int, text: str) -> None:
        self._send(self.mav.statustext_encode(severity, text[:50].encode()))

    # ------------------------------------------------------------------ parameters
    def _param_value(self, param_id: str) -> None:
        spec = self.params.spec(param_id)
        self._send(self.mav.param_value_encode(
            param_id.encode(), self.params.get(param_id), spec.mav_type, len(self.params),
            self.params.index(param_id)))

    def poll(self) -> list[tuple[str, float]]:
        """Read what GCSs sent; answer the parameter protocol.  Returns parameters changed."""
        changed: list[tuple[str, float]] = []
        for ep in self.endpoints:
            for data in ep.recv_all():
                try:
                    msgs = self._rx.parse_buffer(data) or []
                except mav2.MAVError:
                    self.rx_counts["BAD_DATA"] = self.rx_counts.get("BAD_DATA", 0) + 1
                    continue
                for m in msgs:
                    changed.extend(self._handle(m))
        return changed

    def _for_us(self, m) -> bool:
        return getattr(m, "target_system", SYSTEM_ID) in (0, SYSTEM_ID) and getattr(
            m, "target_component", COMPONENT_ID) in (0, COMPONENT_ID)

    def _handle(self, m) -> list[tuple[str, float]]:
        name = m.get_type()
        self.rx_counts[name] = self.rx_counts.get(name, 0) + 1
        if not self._for_us(m):
            return []
        if name in ("PARAM_SET", "COMMAND_LONG", "COMMAND_INT") and not self.auth.check(m).accept:
            if name != "PARAM_SET":  # a refused command is answered DENIED; a PARAM_SET ignored
                self._command_ack(m.command, mav2.MAV_RESULT_DENIED)
            return []
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            result = mav2.MAV_RESULT_UNSUPPORTED
            if self.on_command is not None:
                try:
                    result = int(self.on_command(m))
                except Exception:  # noqa: BLE001 -- a command never stops navigation
                    result = mav2.MAV_RESULT_FAILED
            self._command_ack(m.command, result)
            return []
        if name == "PARAM_REQUEST_LIST":
            for pid in self.params.ids():
                self._param_value(pid)
        elif name == "PARAM_REQUEST_READ":
            ids = self.params.ids()
            if 0 <= m.param_index < len(ids):
                self._param_value(ids[m.param_index])
            elif m.param_id in ids:
                self._param_value(m.param_id)
        elif name == "PARAM_SET":
            pid = m.param_id
            try:
                value = self.params.set(pid, float(m.param_value))
            except KeyError:
                self.statustext(mav2.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown {pid}")
                return []
            except ValueError as exc:
                self.statustext(mav2.MAV_SEVERITY_WARNING, f"PARAM_SET refused: {exc}"[:50])
                self._param_value(pid)
                return []
            if self.on_param_set is not None:
                self.on_param_set(pid, value)
            self._param_value(pid)
            return [(pid, value)]
        return []

    def _command_ack(self, command: int, result: int) -> None:
        self._send(self.mav.command_ack_encode(int(command) & 0xFFFF, int(result)))

    def send_status_now(self, status) -> None:
        """HEARTBEAT + SYS_STATUS at once (a health change is not held back to the 1 Hz slot)."""
        st = status() if callable(status) else status
        self._heartbeat(st)
        self._sys_status(st)

    def link_report(self) -> list[dict]:
        return [{"endpoint": e.spec, "sent": e.sent, "send_errors": e.send_errors,
                 "unsent_no_peer": e.unsent, "sndbuf_bytes": e.sndbuf_bytes,
                 "rcvbuf_bytes": e.rcvbuf_bytes} for e in self.endpoints]

    def close(self) -> None:
        for e in self.endpoints:
            e.close()
