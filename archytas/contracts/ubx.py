"""u-blox UBX codec, shared by the rover-receiver emulator and the nav computer.

Messages (one frame per Zenoh sample on ``keys.ROVER_UBX``; u-blox 8 / M8 protocol layouts, the
field names are the interface description's and pyubx2's):

| message | class/id | bytes | sent |
| --- | --- | --- | --- |
| RXM-RAWX | 0x02 0x15 | 16 + 32 n | every epoch |
| NAV-PVT | 0x01 0x07 | 92 | every epoch |
| NAV-SAT | 0x01 0x35 | 8 + 12 n | every epoch |
| NAV-CLOCK | 0x01 0x22 | 20 | every epoch |
| AID-HUI | 0x0B 0x02 | 72 | first epoch and every 30 s |
| NAV-TIMEGPS | 0x01 0x20 | 16 | every epoch |
| NAV-DOP | 0x01 0x04 | 18 | every epoch |
| NAV-STATUS | 0x01 0x03 | 16 | every epoch |
| NAV-VELNED | 0x01 0x12 | 36 | every epoch |

Answers on the GNSS bridge's ports only (never on Zenoh; ``emulators.gnss_bridge``): ACK-ACK /
ACK-NAK (0x05 0x01 / 0x00, 2 bytes), MON-VER (0x0A 0x04, 40 + 30 n), and the poll answers
CFG-MSG (0x06 0x01, 8), CFG-RATE (0x06 0x08, 6), CFG-PRT (0x06 0x00, 20).

- RXM-RAWX: raw pseudorange, carrier phase, Doppler, C/N0, lock time; receiver time of week,
  week, leap seconds, ``clkReset``;
- NAV-PVT: the receiver's own least-squares fix, velocity, accuracies, pDOP;
- NAV-SAT: satellites in view: C/N0, elevation, azimuth, residual, used flag;
- NAV-CLOCK: receiver clock bias (ns) and drift (ns/s);
- AID-HUI: GPS health, UTC and ionosphere parameters (Klobuchar alpha/beta as float32);
- NAV-TIMEGPS: GPS time of the navigation epoch (iTOW + fTOW, week, leap seconds, accuracy);
- NAV-STATUS: fix type and flags, time to first fix and time since start (older drivers and
  gpsd read the fix state from it);
- NAV-VELNED: velocity in north/east/down, 3D and ground speed, course (cm/s, 1e-5 deg);
- NAV-DOP: dilutions of precision of the receiver's own fix (0.01 units), which autopilot drivers
  (ArduPilot's AP_GPS_UBLOX, PX4's gps driver) read for HDOP/VDOP.

The ionosphere coefficients: the seed's model (eq. 2.18-2.24) is Klobuchar's algorithm with the
amplitude ``A = sum alpha_n phi_m^n`` and period ``P = sum beta_n phi_m^n`` of its eq. 2.19
(``phi_m`` in semicircles, IS-GPS-200's units: s, s/semicircle, ...).  AID-HUI carries exactly
these eight numbers (``klobA0..3``, ``klobB0..3``); the seed's generic set is alpha = (20 ns, 0, 0,
0), beta = (43200 s, 0, 0, 0).  AID-HUI's float32 fields carry them unquantized (the subframe-4
scaling of MGA-GPS-IONO could not represent 20 ns or 12 h exactly).  DC = 5 ns and T_p = 14:00
are constants of the model (``archytas.gnss.atmosphere``).

Encoding is done with ``struct`` (the receiver emits thousands of frames per simulated minute);
``tests/gnss/test_ubx.py`` proves every encoder byte-identical to ``pyubx2.UBXMessage(...)
.serialize()`` with the same fields.  Decoding uses ``pyubx2.UBXReader.parse`` and maps to the
frozen dataclasses below.  ``UbxDecoder.feed`` never raises; rejects are counted by reason.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass

SYNC = b"\xb5\x62"
RXM_RAWX = (0x02, 0x15)
NAV_PVT = (0x01, 0x07)
NAV_SAT = (0x01, 0x35)
NAV_CLOCK = (0x01, 0x22)
AID_HUI = (0x0B, 0x02)
NAV_TIMEGPS = (0x01, 0x20)
NAV_DOP = (0x01, 0x04)
NAV_STATUS = (0x01, 0x03)
NAV_VELNED = (0x01, 0x12)
ACK_ACK = (0x05, 0x01)
ACK_NAK = (0x05, 0x00)
MON_VER = (0x0A, 0x04)
CFG_PRT = (0x06, 0x00)
CFG_MSG = (0x06, 0x01)
CFG_RATE = (0x06, 0x08)
CFG_VALSET = (0x06, 0x8A)
CLASS_CFG = 0x06
GNSS_ID_GPS = 0

# ------------------------------------------------------------------ decoded messages


@dataclass(frozen=True)
class RawxMeasurement:
    gnss_id: int
    sv_id: int
    pr_m: float
    cp_cycles: float
    do_hz: float
    cno_dbhz: int
    locktime_ms: int
    pr_valid: bool
    cp_valid: bool
    half_cyc: bool
    sub_half_cyc: bool = False
    sig_id: int = 0
    pr_std_idx: int = 0  # prStdev: 0.01 m * 2^n
    cp_std_idx: int = 0  # cpStdev: 0.004 cycles * n
    do_std_idx: int = 0  # doStdev: 0.002 Hz * 2^n


@dataclass(frozen=True)
class RawxEpoch:
    rcv_tow_s: float  # receiver time of week (receiver clock)
    week: int
    leap_s: int
    clk_reset: bool  # recStat bit 1: the receiver clock was reset (ms jump) at this epoch
    meas: tuple[RawxMeasurement, ...]
    leap_sec_valid: bool = True


@dataclass(frozen=True)
class NavPvt:
    itow_ms: int
    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    nano_ns: int
    valid_date: bool
    valid_time: bool
    fully_resolved: bool
    t_acc_ns: int
    fix_type: int  # 0 no fix, 2 2D, 3 3D
    gnss_fix_ok: bool
    diff_soln: bool
    num_sv: int
    lon_deg: float
    lat_deg: float
    height_m: float  # above the ellipsoid
    hmsl_m: float  # above mean sea level: height_m - geoid undulation (archytas.geoid)
    h_acc_m: float
    v_acc_m: float
    vel_n_mps: float
    vel_e_mps: float
    vel_d_mps: float
    g_speed_mps: float
    head_mot_deg: float
    s_acc_mps: float
    head_acc_deg: float
    p_dop: float


@dataclass(frozen=True)
class NavSatSv:
    gnss_id: int
    sv_id: int
    cno_dbhz: int
    elev_deg: int
    azim_deg: int
    pr_res_m: float
    quality_ind: int  # 0 no signal ... 4 code locked ... 5-7 code and carrier locked
    sv_used: bool
    health: int  # 0 unknown, 1 healthy, 2 unhealthy
    diff_corr: bool
    eph_avail: bool = True


@dataclass(frozen=True)
class NavSat:
    itow_ms: int
    svs: tuple[NavSatSv, ...]


@dataclass(frozen=True)
class NavClock:
    itow_ms: int
    clk_b_ns: int
    clk_d_nsps: int
    t_acc_ns: int
    f_acc_psps: int


@dataclass(frozen=True)
class IonoUtc:
    """AID-HUI: Klobuchar / seed eq. 2.19 coefficients and UTC parameters."""

    alpha: tuple[float, float, float, float]  # s, s/semicircle, s/semicircle^2, s/semicircle^3
    beta: tuple[float, float, float, float]  # s, s/semicircle, ...
    leap_s: int = 18
    health_mask: int = 0
    utc_a0_s: float = 0.0
    utc_a1_sps: float = 0.0
    utc_tow_s: int = 0
    utc_wnt: int = 0
    utc_wnf: int = 0
    utc_dn: int = 0
    utc_lsf: int = 18
    health_valid: bool = True
    utc_valid: bool = True
    iono_valid: bool = True


@dataclass(frozen=True)
class NavTimeGps:
    itow_ms: int
    ftow_ns: int  # iTOW + fTOW = the epoch's GPS time of week; fTOW in -500000..500000 ns
    week: int
    leap_s: int
    t_acc_ns: int
    tow_valid: bool = True
    week_valid: bool = True
    leap_s_valid: bool = True


@dataclass(frozen=True)
class NavDop:
    itow_ms: int
    g_dop: float
    p_dop: float
    t_dop: float
    v_dop: float
    h_dop: float
    n_dop: float
    e_dop: float


@dataclass(frozen=True)
class NavStatus:
    itow_ms: int
    gps_fix: int  # 0 no fix, 2 2D, 3 3D
    gps_fix_ok: bool
    diff_soln: bool
    wkn_set: bool
    tow_set: bool
    ttff_ms: int
    msss_ms: int


@dataclass(frozen=True)
class NavVelNed:
    itow_ms: int
    vel_n_mps: float
    vel_e_mps: float
    vel_d_mps: float
    speed_mps: float  # 3D
    g_speed_mps: float
    heading_deg: float
    s_acc_mps: float
    c_acc_deg: float


UbxMessage = (RawxEpoch | NavPvt | NavSat | NavClock | IonoUtc | NavTimeGps | NavDop | NavStatus
              | NavVelNed)

# ------------------------------------------------------------------ framing


def checksum(body: bytes) -> bytes:
    """8-bit Fletcher over class, id, length and payload (u-blox protocol §32.4)."""
    a = b = 0
    for x in body:
        a = (a + x) & 0xFF
        b = (b + a) & 0xFF
    return bytes((a, b))


def frame(cls: int, mid: int, payload: bytes) -> bytes:
    body = struct.pack("<BBH", cls, mid, len(payload)) + payload
    return SYNC + body + checksum(body)


# ------------------------------------------------------------------ encoders

_RAWX_HEAD = struct.Struct("<dHbBBB2x")
_RAWX_MEAS = struct.Struct("<ddfBBBBHBBBBBx")
_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiIIiiiiiIIHH4xihH")
_SAT_HEAD = struct.Struct("<IBB2x")
_SAT_SV = struct.Struct("<BBBbhhI")
_CLOCK = struct.Struct("<IiiII")
_HUI = struct.Struct("<IddihhhhhhffffffffI")
_TIMEGPS = struct.Struct("<IihbBI")
_DOP = struct.Struct("<I7H")
_STATUS = struct.Struct("<IBBBBII")
_VELNED = struct.Struct("<IiiiIIiII")
_CFG_RATE = struct.Struct("<HHH")
_CFG_PRT_UART = struct.Struct("<BBHIIHHHH")


def encode_rawx(ep: RawxEpoch) -> bytes:
    rec_stat = (1 if ep.leap_sec_valid else 0) | (2 if ep.clk_reset else 0)
    parts = [_RAWX_HEAD.pack(ep.rcv_tow_s, ep.week, ep.leap_s, len(ep.meas), rec_stat, 1)]
    for m in ep.meas:
        trk = (1 if m.pr_valid else 0) | (2 if m.cp_valid else 0) | (4 if m.half_cyc else 0) \
            | (8 if m.sub_half_cyc else 0)
        parts.append(_RAWX_MEAS.pack(
            m.pr_m, m.cp_cycles, m.do_hz, m.gnss_id, m.sv_id, m.sig_id, 0,
            min(int(m.locktime_ms), 64500), max(0, min(int(m.cno_dbhz), 255)),
            m.pr_std_idx & 0x0F, m.cp_std_idx & 0x0F, m.do_std_idx & 0x0F, trk))
    return frame(*RXM_RAWX, b"".join(parts))


def _i(v: float, scale: float) -> int:
    return int(round(v / scale))


def encode_nav_pvt(p: NavPvt) -> bytes:
    valid = (1 if p.valid_date else 0) | (2 if p.valid_time else 0) | (4 if p.fully_resolved else 0)
    flags = (1 if p.gnss_fix_ok else 0) | (2 if p.diff_soln else 0)
    payload = _PVT.pack(
        p.itow_ms, p.year, p.month, p.day, p.hour, p.minute, p.second, valid, p.t_acc_ns,
        p.nano_ns, p.fix_type, flags, 0, p.num_sv, _i(p.lon_deg, 1e-7), _i(p.lat_deg, 1e-7),
        _i(p.height_m, 1e-3), _i(p.hmsl_m, 1e-3), max(0, _i(p.h_acc_m, 1e-3)),
        max(0, _i(p.v_acc_m, 1e-3)), _i(p.vel_n_mps, 1e-3), _i(p.vel_e_mps, 1e-3),
        _i(p.vel_d_mps, 1e-3), _i(p.g_speed_mps, 1e-3), _i(p.head_mot_deg, 1e-5),
        max(0, _i(p.s_acc_mps, 1e-3)), max(0, _i(p.head_acc_deg, 1e-5)),
        max(0, min(_i(p.p_dop, 0.01), 65535)), 0, 0, 0, 0)
    return frame(*NAV_PVT, payload)


def encode_nav_sat(s: NavSat) -> bytes:
    parts = [_SAT_HEAD.pack(s.itow_ms, 1, len(s.svs))]
    for v in s.svs:
        flags = (v.quality_ind & 7) | (8 if v.sv_used else 0) | ((v.health & 3) << 4) \
            | (64 if v.diff_corr else 0) | ((1 << 8) if v.eph_avail else 0) \
            | ((1 << 11) if v.eph_avail else 0)
        parts.append(_SAT_SV.pack(v.gnss_id, v.sv_id, max(0, min(v.cno_dbhz, 255)),
                                  max(-90, min(v.elev_deg, 90)), v.azim_deg,
                                  max(-32768, min(_i(v.pr_res_m, 0.1), 32767)), flags))
    return frame(*NAV_SAT, b"".join(parts))


def encode_nav_clock(c: NavClock) -> bytes:
    return frame(*NAV_CLOCK, _CLOCK.pack(c.itow_ms, c.clk_b_ns, c.clk_d_nsps, c.t_acc_ns,
                                         c.f_acc_psps))


def encode_aid_hui(h: IonoUtc) -> bytes:
    flags = (1 if h.health_valid else 0) | (2 if h.utc_valid else 0) | (4 if h.iono_valid else 0)
    payload = _HUI.pack(h.health_mask, h.utc_a0_s, h.utc_a1_sps, h.utc_tow_s, h.utc_wnt,
                        h.leap_s, h.utc_wnf, h.utc_dn, h.utc_lsf, 0, *h.alpha, *h.beta, flags)
    return frame(*AID_HUI, payload)


def encode_nav_timegps(t: NavTimeGps) -> bytes:
    valid = (1 if t.tow_valid else 0) | (2 if t.week_valid else 0) | (4 if t.leap_s_valid else 0)
    return frame(*NAV_TIMEGPS, _TIMEGPS.pack(t.itow_ms, t.ftow_ns, t.week, t.leap_s, valid,
                                             t.t_acc_ns))


def _dop(v: float) -> int:
    """0.01 units; no geometry (NaN, infinite) is the field's largest value, 655.35."""
    return max(0, min(_i(v, 0.01), 65535)) if math.isfinite(v) else 65535


def encode_nav_dop(d: NavDop) -> bytes:
    return frame(*NAV_DOP, _DOP.pack(d.itow_ms, *(_dop(x) for x in (
        d.g_dop, d.p_dop, d.t_dop, d.v_dop, d.h_dop, d.n_dop, d.e_dop))))


def encode_nav_status(st: NavStatus) -> bytes:
    flags = (1 if st.gps_fix_ok else 0) | (2 if st.diff_soln else 0) | (4 if st.wkn_set else 0) \
        | (8 if st.tow_set else 0)
    return frame(*NAV_STATUS, _STATUS.pack(st.itow_ms, st.gps_fix, flags, 0, 0,
                                           max(0, st.ttff_ms), max(0, st.msss_ms)))


def encode_nav_velned(v: NavVelNed) -> bytes:
    return frame(*NAV_VELNED, _VELNED.pack(
        v.itow_ms, _i(v.vel_n_mps, 0.01), _i(v.vel_e_mps, 0.01), _i(v.vel_d_mps, 0.01),
        max(0, _i(v.speed_mps, 0.01)), max(0, _i(v.g_speed_mps, 0.01)),
        _i(v.heading_deg, 1e-5), max(0, _i(v.s_acc_mps, 0.01)), max(0, _i(v.c_acc_deg, 1e-5))))


def encode_ack(cls: int, mid: int, ok: bool) -> bytes:
    """ACK-ACK (ok) or ACK-NAK for the CFG message (cls, mid) received."""
    return frame(*(ACK_ACK if ok else ACK_NAK), bytes((cls & 0xFF, mid & 0xFF)))


def encode_mon_ver(sw_version: str, hw_version: str, extensions: tuple[str, ...]) -> bytes:
    """MON-VER: swVersion CH[30], hwVersion CH[10], then one CH[30] per extension (NUL-padded,
    ASCII; a longer string is refused, not cut)."""
    def field(text: str, n: int) -> bytes:
        b = text.encode("ascii")
        if len(b) > n - 1:
            raise ValueError(f"MON-VER string {text!r} longer than {n - 1} characters")
        return b.ljust(n, b"\0")
    return frame(*MON_VER, field(sw_version, 30) + field(hw_version, 10)
                 + b"".join(field(e, 30) for e in extensions))


def encode_cfg_msg_rates(msg_cls: int, msg_id: int, rates: tuple[int, ...]) -> bytes:
    """CFG-MSG answer to a poll, as receivers give it: the 8-byte form with the rate of (class,
    id) on each of the six I/O ports (DDC, UART1, UART2, USB, SPI, reserved)."""
    if len(rates) != 6:
        raise ValueError(f"CFG-MSG carries six port rates, got {len(rates)}")
    return frame(*CFG_MSG, bytes((msg_cls & 0xFF, msg_id & 0xFF))
                 + bytes(max(0, min(int(r), 255)) for r in rates))


def encode_cfg_rate(meas_rate_ms: int, nav_rate: int, time_ref: int) -> bytes:
    """CFG-RATE (answer to a poll): measurement period (ms), measurements per solution, time
    reference (0 UTC, 1 GPS)."""
    return frame(*CFG_RATE, _CFG_RATE.pack(meas_rate_ms, nav_rate, time_ref))


def encode_cfg_prt_uart(port_id: int, baud: int, in_proto_mask: int,
                        out_proto_mask: int) -> bytes:
    """CFG-PRT for a UART (answer to a poll): 8N1 (mode 0x08C0), the protocol masks (bit 0 UBX,
    bit 1 NMEA, bit 5 RTCM 3)."""
    return frame(*CFG_PRT, _CFG_PRT_UART.pack(port_id, 0, 0, 0x08C0, baud, in_proto_mask,
                                              out_proto_mask, 0, 0))


def encode(msg: UbxMessage) -> bytes:
    if isinstance(msg, RawxEpoch):
        return encode_rawx(msg)
    if isinstance(msg, NavPvt):
        return encode_nav_pvt(msg)
    if isinstance(msg, NavSat):
        return encode_nav_sat(msg)
    if isinstance(msg, NavClock):
        return encode_nav_clock(msg)
    if isinstance(msg, IonoUtc):
        return encode_aid_hui(msg)
    if isinstance(msg, NavTimeGps):
        return encode_nav_timegps(msg)
    if isinstance(msg, NavDop):
        return encode_nav_dop(msg)
    if isinstance(msg, NavStatus):
        return encode_nav_status(msg)
    if isinstance(msg, NavVelNed):
        return encode_nav_velned(msg)
    raise TypeError(f"cannot encode {type(msg).__name__} as UBX")


# ------------------------------------------------------------------ decoder

_KNOWN = {RXM_RAWX: "RXM-RAWX", NAV_PVT: "NAV-PVT", NAV_SAT: "NAV-SAT", NAV_CLOCK: "NAV-CLOCK",
          AID_HUI: "AID-HUI", NAV_TIMEGPS: "NAV-TIMEGPS", NAV_DOP: "NAV-DOP",
          NAV_STATUS: "NAV-STATUS", NAV_VELNED: "NAV-VELNED"}


def _length_ok(key: tuple[int, int], n: int) -> bool:
    if key == RXM_RAWX:
        return n >= 16 and (n - 16) % 32 == 0
    if key == NAV_SAT:
        return n >= 8 and (n - 8) % 12 == 0
    return n == {NAV_PVT: 92, NAV_CLOCK: 20, AID_HUI: 72, NAV_TIMEGPS: 16, NAV_DOP: 18,
                 NAV_STATUS: 16, NAV_VELNED: 36}[key]


def _count_ok(key: tuple[int, int], payload: bytes) -> bool:
    """RXM-RAWX numMeas (payload byte 11) and NAV-SAT numSvs (byte 5) must match the length."""
    if key == RXM_RAWX:
        return payload[11] == (len(payload) - 16) // 32
    if key == NAV_SAT:
        return payload[5] == (len(payload) - 8) // 12
    return True


class UbxDecoder:
    """``feed(frame)`` -> decoded message or None.  Never raises.  ``accepted`` counts good
    frames, ``rejected`` (Counter) bad ones by reason: garbage (no sync), truncated, bad_length
    (declared length disagrees with the frame or the message definition), bad_checksum,
    unknown (valid frame of a class/id we do not decode), parse_error, inconsistent
    (RAWX numMeas disagrees with the payload)."""

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.by_type: Counter[str] = Counter()

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1

    def feed(self, data: bytes) -> UbxMessage | None:
        try:
            return self._feed(bytes(data))
        except Exception:  # noqa: BLE001 -- the decoder's contract: never raise
            self._reject("parse_error")
            return None

    def _feed(self, data: bytes) -> UbxMessage | None:
        if len(data) < 2 and SYNC.startswith(data):
            self._reject("truncated")
            return None
        if data[:2] != SYNC:
            self._reject("garbage")
            return None
        if len(data) < 8:
            self._reject("truncated")
            return None
        length = int.from_bytes(data[4:6], "little")
        if len(data) < length + 8:
            self._reject("truncated")
            return None
        if len(data) > length + 8:
            self._reject("bad_length")
            return None
        if checksum(data[2:-2]) != data[-2:]:
            self._reject("bad_checksum")
            return None
        key = (data[2], data[3])
        if key not in _KNOWN:
            self._reject("unknown")
            return None
        if not _length_ok(key, length):
            self._reject("bad_length")
            return None
        if not _count_ok(key, data[6:-2]):  # pyubx2 raises on a count that disagrees (fuzzing)
            self._reject("inconsistent")
            return None
        from pyubx2 import UBXReader  # lazily: pyubx2's import is not free

        m = UBXReader.parse(data)
        out = _from_pyubx2(key, m)
        if out is None:
            self._reject("inconsistent")
            return None
        self.accepted += 1
        self.by_type[_KNOWN[key]] += 1
        return out

    def feed_stream(self, data: bytes) -> list[UbxMessage]:
        """Split a byte stream (e.g. ``rover.ubx``) into frames, resynchronising on the sync
        characters; each run of bytes between frames counts once as ``garbage``."""
        out: list[UbxMessage] = []
        i, n = 0, len(data)
        in_garbage = False
        while i < n:
            if data[i:i + 2] != SYNC:
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            if i + 6 > n:
                self._reject("truncated")
                break
            end = i + 8 + int.from_bytes(data[i + 4:i + 6], "little")
            if end > n:
                if data.find(SYNC, i + 2) < 0:
                    self._reject("truncated")  # a frame cut off at the end of the stream
                    break
                end = -1  # a false sync inside garbage: keep scanning
            if end < 0:
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            cand = data[i:end]
            if checksum(cand[2:-2]) != cand[-2:]:
                if not in_garbage:
                    self._reject("garbage")
                    in_garbage = True
                i += 1
                continue
            in_garbage = False
            msg = self.feed(cand)
            if msg is not None:
                out.append(msg)
            i = end
        return out


def _from_pyubx2(key: tuple[int, int], m) -> UbxMessage | None:
    if key == RXM_RAWX:
        meas = []
        for k in range(1, m.numMeas + 1):
            g = lambda name: getattr(m, f"{name}_{k:02d}")  # noqa: E731, B023 -- used in this pass
            meas.append(RawxMeasurement(
                gnss_id=g("gnssId"), sv_id=g("svId"), pr_m=g("prMes"), cp_cycles=g("cpMes"),
                do_hz=g("doMes"), cno_dbhz=g("cno"), locktime_ms=g("locktime"),
                pr_valid=bool(g("prValid")), cp_valid=bool(g("cpValid")),
                half_cyc=bool(g("halfCyc")), sub_half_cyc=bool(g("subHalfCyc")),
                sig_id=g("sigId"), pr_std_idx=g("prStd"), cp_std_idx=g("cpStd"),
                do_std_idx=g("doStd")))
        if len(meas) * 32 + 16 != len(m.payload):
            return None
        return RawxEpoch(rcv_tow_s=m.rcvTow, week=m.week, leap_s=m.leapS,
                         clk_reset=bool(m.clkReset), meas=tuple(meas),
                         leap_sec_valid=bool(m.leapSec))
    if key == NAV_PVT:
        return NavPvt(
            itow_ms=m.iTOW, year=m.year, month=m.month, day=m.day, hour=m.hour, minute=m.min,
            second=m.second, nano_ns=m.nano, valid_date=bool(m.validDate),
            valid_time=bool(m.validTime), fully_resolved=bool(m.fullyResolved),
            t_acc_ns=m.tAcc, fix_type=m.fixType, gnss_fix_ok=bool(m.gnssFixOk),
            diff_soln=bool(m.diffSoln), num_sv=m.numSV, lon_deg=m.lon, lat_deg=m.lat,
            height_m=m.height / 1e3, hmsl_m=m.hMSL / 1e3, h_acc_m=m.hAcc / 1e3,
            v_acc_m=m.vAcc / 1e3, vel_n_mps=m.velN / 1e3, vel_e_mps=m.velE / 1e3,
            vel_d_mps=m.velD / 1e3, g_speed_mps=m.gSpeed / 1e3, head_mot_deg=m.headMot,
            s_acc_mps=m.sAcc / 1e3, head_acc_deg=m.headAcc, p_dop=m.pDOP)
    if key == NAV_SAT:
        svs = []
        for k in range(1, m.numSvs + 1):
            g = lambda name: getattr(m, f"{name}_{k:02d}")  # noqa: E731, B023 -- used in this pass
            svs.append(NavSatSv(
                gnss_id=g("gnssId"), sv_id=g("svId"), cno_dbhz=g("cno"), elev_deg=g("elev"),
                azim_deg=g("azim"), pr_res_m=g("prRes"), quality_ind=g("qualityInd"),
                sv_used=bool(g("svUsed")), health=g("health"), diff_corr=bool(g("diffCorr")),
                eph_avail=bool(g("ephAvail"))))
        if len(svs) * 12 + 8 != len(m.payload):
            return None
        return NavSat(itow_ms=m.iTOW, svs=tuple(svs))
    if key == NAV_CLOCK:
        return NavClock(itow_ms=m.iTOW, clk_b_ns=m.clkB, clk_d_nsps=m.clkD, t_acc_ns=m.tAcc,
                        f_acc_psps=m.fAcc)
    if key == NAV_TIMEGPS:
        return NavTimeGps(itow_ms=m.iTOW, ftow_ns=m.fTOW, week=m.week, leap_s=m.leapS,
                          t_acc_ns=m.tAcc, tow_valid=bool(m.towValid),
                          week_valid=bool(m.weekValid), leap_s_valid=bool(m.leapSValid))
    if key == NAV_DOP:
        return NavDop(itow_ms=m.iTOW, g_dop=m.gDOP, p_dop=m.pDOP, t_dop=m.tDOP, v_dop=m.vDOP,
                      h_dop=m.hDOP, n_dop=m.nDOP, e_dop=m.eDOP)
    if key == NAV_STATUS:
        return NavStatus(itow_ms=m.iTOW, gps_fix=m.gpsFix, gps_fix_ok=bool(m.gpsFixOk),
                         diff_soln=bool(m.diffSoln), wkn_set=bool(m.wknSet),
                         tow_set=bool(m.towSet), ttff_ms=m.ttff, msss_ms=m.msss)
    if key == NAV_VELNED:
        return NavVelNed(itow_ms=m.iTOW, vel_n_mps=m.velN / 100, vel_e_mps=m.velE / 100,
                         vel_d_mps=m.velD / 100, speed_mps=m.speed / 100,
                         g_speed_mps=m.gSpeed / 100, heading_deg=m.heading,
                         s_acc_mps=m.sAcc / 100, c_acc_deg=m.cAcc)
    flags = int.from_bytes(m.flags, "little") if isinstance(m.flags, bytes) else int(m.flags)
    hm = m.health
    health = int.from_bytes(hm, "little") if isinstance(hm, bytes) else int(hm)
    return IonoUtc(
        alpha=(m.klobA0, m.klobA1, m.klobA2, m.klobA3),
        beta=(m.klobB0, m.klobB1, m.klobB2, m.klobB3),
        leap_s=m.utcLS, health_mask=health, utc_a0_s=m.utcA0, utc_a1_sps=m.utcA1,
        utc_tow_s=m.utcTOW, utc_wnt=m.utcWNT, utc_wnf=m.utcWNF, utc_dn=m.utcDNs,
        utc_lsf=m.utcLSF, health_valid=bool(flags & 1), utc_valid=bool(flags & 2),
        iono_valid=bool(flags & 4))


_ANSWERS = {ACK_ACK: "ACK-ACK", ACK_NAK: "ACK-NAK", MON_VER: "MON-VER", CFG_MSG: "CFG-MSG",
            CFG_RATE: "CFG-RATE", CFG_PRT: "CFG-PRT"}


def message_name(frame_bytes: bytes) -> str | None:
    """'RXM-RAWX', 'NAV-PVT', 'ACK-ACK', ... for a frame of ours (no validation), else None."""
    if len(frame_bytes) < 4 or frame_bytes[:2] != SYNC:
        return None
    key = (frame_bytes[2], frame_bytes[3])
    return _KNOWN.get(key) or _ANSWERS.get(key)
