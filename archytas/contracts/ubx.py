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
| RXM-SFRBX | 0x02 0x13 | 8 + 4 x 10 | per tracked satellite, each completed LNAV subframe |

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
  (ArduPilot's AP_GPS_UBLOX, PX4's gps driver) read for HDOP/VDOP;
- RXM-SFRBX: one GPS L1 C/A LNAV subframe (10 words) of one satellite, the broadcast ephemeris
  (subframes 1-3) and the ionosphere / UTC parameters (subframe 4 page 18) that RTKLIB
  (convbin, rtkrcv, str2str) and autopilot raw loggers take their ephemerides from; the encoder
  is the "GPS LNAV" section below.  ``UbxDecoder`` accepts it (checksum, length, numWords) and
  ignores it: the nav computer takes its ephemerides from the reference station's RTCM 1019.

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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from archytas.gnss.ephemeris import PI_GPS

if TYPE_CHECKING:
    from archytas.gnss.ephemeris import Ephemeris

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
RXM_SFRBX = (0x02, 0x13)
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


# ------------------------------------------------------------------ GPS LNAV subframes
#
# IS-GPS-200 (rev. N) section 20.3: the L1 C/A navigation message.  A subframe is 10 words of
# 30 bits (24 data bits d1..d24, d1 first, then 6 parity bits D25..D30), 6 s long; five subframes
# make a 30 s frame, subframes 4 and 5 are subcommutated over 25 pages (a 12.5 min superframe,
# restarted at page 1 at the start of each week, 20.3.4.1).  Bits below are numbered within the
# word's 24 data bits, MSB first, as the tables number them (bit 1 of a word = the subframe's
# bit 30 (k - 1) + 1).

LNAV_PREAMBLE = 0b10001011  # TLM word bits 1-8 (20.3.3.1, Figure 20-2)
LNAV_TOW_COUNTS_PER_WEEK = 100_800  # HOW TOW count: 6 s units, 0..100799 (20.3.3.2)
LNAV_IONO_UTC_PAGE = 18  # subframe 4 page 18: ionospheric and UTC data (Table 20-V)
LNAV_IONO_UTC_SV_ID = 56  # its SV (page) ID (20.3.3.5.1.1, Table 20-V)
_W24 = 0xFFFFFF
_W30 = 0x3FFFFFFF

# IS-GPS-200 Table 20-XIV (parity encoding equations): for D25..D30, the previous word's bit
# (D29* or D30*) the sum starts from and the source data bits d1..d24 added to it (modulo 2).
LNAV_PARITY_EQUATIONS: tuple[tuple[int, tuple[int, ...]], ...] = (
    (29, (1, 2, 3, 5, 6, 10, 11, 12, 13, 14, 17, 18, 20, 23)),  # D25
    (30, (2, 3, 4, 6, 7, 11, 12, 13, 14, 15, 18, 19, 21, 24)),  # D26
    (29, (1, 3, 4, 5, 7, 8, 12, 13, 14, 15, 16, 19, 20, 22)),  # D27
    (30, (2, 4, 5, 6, 8, 9, 13, 14, 15, 16, 17, 20, 21, 23)),  # D28
    (30, (1, 3, 5, 6, 7, 9, 10, 14, 15, 16, 17, 18, 21, 22, 24)),  # D29
    (29, (3, 5, 6, 8, 9, 10, 11, 13, 15, 19, 22, 23, 24)),  # D30
)
# the same equations as masks over a 24-bit data word (d1 = bit 23 of the integer)
_PARITY_MASKS = tuple((prev, sum(1 << (24 - i) for i in bits))
                      for prev, bits in LNAV_PARITY_EQUATIONS)


def lnav_parity(data24: int, d29_prev: int, d30_prev: int) -> int:
    """D25..D30 (D25 the MSB of the 6-bit result) of a word whose source data bits are
    ``data24``, after a word ending in D29* = ``d29_prev``, D30* = ``d30_prev`` (Table 20-XIV)."""
    out = 0
    for prev, mask in _PARITY_MASKS:
        start = d29_prev if prev == 29 else d30_prev
        out = (out << 1) | (start ^ ((data24 & mask).bit_count() & 1))
    return out


def _solve_t_bits(data24: int, d29_prev: int, d30_prev: int) -> int:
    """Bits 23-24 of the HOW and of word 10 carry no information: they are chosen so that the
    word's D29 and D30 are zero (20.3.5.2), so that every subframe's TLM follows D29* = D30* = 0.
    Always solvable: D29 contains d24 and not d23, D30 both (Table 20-XIV)."""
    base = data24 & ~0b11
    for t in (0b00, 0b01, 0b10, 0b11):
        if lnav_parity(base | t, d29_prev, d30_prev) & 0b11 == 0:
            return base | t
    raise AssertionError("unreachable: D29/D30 always solvable by d23, d24")


def lnav_transmitted_words(data: Sequence[int]) -> list[int]:
    """The 10 source data words of a subframe (24 bits each, the t bits of words 2 and 10 are
    overwritten) -> the 10 words as the satellite transmits them (20.3.5): D1..D24 = d1..d24
    XOR D30* of the previous word, D25..D30 the parity of Table 20-XIV; word 1 follows the
    previous subframe's word 10, whose D29 = D30 = 0."""
    if len(data) != 10:
        raise ValueError("an LNAV subframe has 10 words")
    out = []
    p29 = p30 = 0
    for k, d in enumerate(data):
        if not 0 <= d <= _W24:
            raise ValueError(f"word {k + 1}: {d} is not 24 bits")
        if k in (1, 9):
            d = _solve_t_bits(d, p29, p30)
        par = lnav_parity(d, p29, p30)
        out.append(((d ^ (_W24 if p30 else 0)) << 6) | par)
        p29, p30 = (par >> 1) & 1, par & 1
    return out


def sfrbx_gps_dwrds(transmitted: Sequence[int]) -> list[int]:
    """The transmitted 30-bit words -> RXM-SFRBX ``dwrd`` values, the way a u-blox M8 reports
    GPS L1 C/A: each word right-aligned (bits 29..0; the 2 MSBs are padding, zero here), with
    the inversion that D30* = 1 implies undone on all 30 bits.  The data bits (29..6) are then
    the source bits d1..d24, which is what RTKLIB's ``decode_nav`` takes (``dwrd >> 6``, no
    parity check); the parity bits are the transmitted D25..D30 complemented after a D30* of 1.
    The u-blox integration manuals (RXM-SFRBX, "Broadcast navigation data": "where the parity
    checking algorithm requires data to be inverted before it is decoded (e.g. GPS L1C/A), the
    receiver carries this out before the message output") say the data part; a recorded u-blox
    subframe (``tests/gnss/test_ubx_sfrbx.py``) shows the parity part."""
    out = []
    p30 = 0
    for w in transmitted:
        out.append((w ^ (_W30 if p30 else 0)) & _W30)
        p30 = w & 1
    return out


class _Bits:
    """Fields of a subframe's data bits, MSB first; ``words()`` splits them into 24-bit words."""

    def __init__(self) -> None:
        self.v = 0
        self.n = 0

    def u(self, value: int, n: int, name: str = "") -> None:
        if not 0 <= value < (1 << n):
            raise ValueError(f"LNAV field {name or '?'}: {value} does not fit {n} unsigned bits")
        self.v = (self.v << n) | value
        self.n += n

    def s(self, value: int, n: int, name: str = "") -> None:
        if not -(1 << (n - 1)) <= value < (1 << (n - 1)):
            raise ValueError(f"LNAV field {name or '?'}: {value} does not fit {n} signed bits")
        self.u(value & ((1 << n) - 1), n, name)

    def words(self) -> list[int]:
        if self.n != 240:
            raise AssertionError(f"subframe has {self.n} data bits, not 240")
        return [(self.v >> (24 * (9 - k))) & _W24 for k in range(10)]


def _q(v: float, lsb: float, semicircles: bool = False) -> int:
    """A value in its field's units: radians -> semicircles (IS-GPS-200's pi) when the field is
    an angle, then the nearest multiple of the LSB."""
    return round((v / PI_GPS if semicircles else v) / lsb)


def lnav_schedule(t_end_gps_s: float) -> tuple[int, int, int]:
    """The subframe that ends at ``t_end_gps_s`` (a multiple of 6 s of GPS time) ->
    (subframe ID 1..5, page 1..25 of its frame, the TOW count its HOW carries).  Subframe k of a
    frame starts at tow mod 30 = 6 (k - 1); the frame's page is (frame of the week) mod 25 + 1;
    the HOW carries the truncated TOW count of the *next* subframe's start, i.e. of this one's end
    (20.3.3.2), 0 for the week's last subframe."""
    end = round(t_end_gps_s)
    if abs(t_end_gps_s - end) > 1e-6 or end % 6:
        raise ValueError(f"{t_end_gps_s} is not a subframe boundary")
    tow_start = (end - 6) % 604_800
    sf_id = tow_start % 30 // 6 + 1
    page = tow_start // 30 % 25 + 1
    return sf_id, page, (end % 604_800) // 6 % LNAV_TOW_COUNTS_PER_WEEK


def _tlm_how(b: _Bits, tow_count: int, subframe_id: int, alert: bool, anti_spoof: bool) -> None:
    # TLM word (20.3.3.1): preamble, 14-bit TLM message (0), integrity status flag, reserved bit
    b.u(LNAV_PREAMBLE, 8, "preamble")
    b.u(0, 14, "TLM message")
    b.u(0, 1, "integrity status flag")
    b.u(0, 1, "reserved")
    # HOW (20.3.3.2): 17-bit TOW count, alert flag, anti-spoof flag, subframe ID, 2 t bits
    b.u(tow_count, 17, "TOW count")
    b.u(int(alert), 1, "alert")
    b.u(int(anti_spoof), 1, "anti-spoof")
    b.u(subframe_id, 3, "subframe ID")
    b.u(0, 2, "t")


def lnav_subframe_data(subframe_id: int, tow_count: int, week: int,
                       eph: Ephemeris | None = None, iono_utc: IonoUtc | None = None, *,
                       alert: bool = False, anti_spoof: bool = False) -> list[int]:
    """The 10 source data words (24 bits each, t bits zero) of subframe 1, 2 or 3 of ``eph``
    or of subframe 4 page 18 from ``iono_utc``.  ``week``: the GPS week of transmission (full;
    subframe 1 carries it modulo 1024).  Layouts and scale factors: Table 20-I (subframe 1),
    Table 20-III (subframes 2 and 3), Tables 20-IX (UTC) and 20-X (ionosphere) with
    20.3.3.5.1.6-7 (subframe 4 page 18, the page layout of Figure 20-1 sheet 8 / Table 20-V);
    angles in the message are semicircles."""
    b = _Bits()
    _tlm_how(b, tow_count, subframe_id, alert, anti_spoof)
    if subframe_id in (1, 2, 3) and eph is None:
        raise ValueError(f"subframe {subframe_id} needs an ephemeris")
    if subframe_id == 1 and eph is not None:  # Table 20-I
        b.u(week % 1024, 10, "WN")  # word 3
        b.u(eph.l2_code, 2, "codes on L2")
        b.u(eph.ura_index, 4, "URA index")
        b.u(eph.health, 6, "SV health")
        b.u(eph.iodc >> 8, 2, "IODC MSBs")
        b.u(eph.l2p_flag, 1, "L2 P data flag")  # word 4
        b.u(0, 23 + 24 + 24 + 16, "reserved")  # words 4-7
        b.s(_q(eph.tgd_s, 2.0**-31), 8, "TGD")  # word 7
        b.u(eph.iodc & 0xFF, 8, "IODC LSBs")  # word 8
        b.u(_q(eph.toc_s, 2.0**4), 16, "toc")
        b.s(_q(eph.af2_sps2, 2.0**-55), 8, "af2")  # word 9
        b.s(_q(eph.af1_sps, 2.0**-43), 16, "af1")
        b.s(_q(eph.af0_s, 2.0**-31), 22, "af0")  # word 10
        b.u(0, 2, "t")
    elif subframe_id == 2 and eph is not None:  # Table 20-III
        b.u(eph.iode, 8, "IODE")  # word 3
        b.s(_q(eph.crs_m, 2.0**-5), 16, "Crs")
        b.s(_q(eph.delta_n_radps, 2.0**-43, True), 16, "delta n")  # word 4
        b.s(_q(eph.m0_rad, 2.0**-31, True), 32, "M0")  # words 4-5
        b.s(_q(eph.cuc_rad, 2.0**-29), 16, "Cuc")  # word 6
        b.u(_q(eph.e, 2.0**-33), 32, "e")  # words 6-7
        b.s(_q(eph.cus_rad, 2.0**-29), 16, "Cus")  # word 8
        b.u(_q(eph.sqrt_a_sqrtm, 2.0**-19), 32, "sqrt A")  # words 8-9
        b.u(_q(eph.toe_s, 2.0**4), 16, "toe")  # word 10
        b.u(eph.fit_interval_flag, 1, "fit interval flag")
        b.u(0, 5, "AODO")
        b.u(0, 2, "t")
    elif subframe_id == 3 and eph is not None:  # Table 20-III
        b.s(_q(eph.cic_rad, 2.0**-29), 16, "Cic")  # word 3
        b.s(_q(eph.omega0_rad, 2.0**-31, True), 32, "Omega0")  # words 3-4
        b.s(_q(eph.cis_rad, 2.0**-29), 16, "Cis")  # word 5
        b.s(_q(eph.i0_rad, 2.0**-31, True), 32, "i0")  # words 5-6
        b.s(_q(eph.crc_m, 2.0**-5), 16, "Crc")  # word 7
        b.s(_q(eph.omega_rad, 2.0**-31, True), 32, "omega")  # words 7-8
        b.s(_q(eph.omega_dot_radps, 2.0**-43, True), 24, "Omega dot")  # word 9
        b.u(eph.iode, 8, "IODE")  # word 10
        b.s(_q(eph.idot_radps, 2.0**-43, True), 14, "IDOT")
        b.u(0, 2, "t")
    elif subframe_id == 4:  # page 18: Tables 20-IX (UTC), 20-X (ionosphere), 20.3.3.5.1.6-7
        if iono_utc is None:
            raise ValueError("subframe 4 page 18 needs the ionosphere and UTC parameters")
        h = iono_utc
        b.u(0b01, 2, "data ID")  # word 3
        b.u(LNAV_IONO_UTC_SV_ID, 6, "SV ID")
        b.s(_q(h.alpha[0], 2.0**-30), 8, "alpha0")
        b.s(_q(h.alpha[1], 2.0**-27), 8, "alpha1")
        b.s(_q(h.alpha[2], 2.0**-24), 8, "alpha2")  # word 4
        b.s(_q(h.alpha[3], 2.0**-24), 8, "alpha3")
        b.s(_q(h.beta[0], 2.0**11), 8, "beta0")
        b.s(_q(h.beta[1], 2.0**14), 8, "beta1")  # word 5
        b.s(_q(h.beta[2], 2.0**16), 8, "beta2")
        b.s(_q(h.beta[3], 2.0**16), 8, "beta3")
        b.s(_q(h.utc_a1_sps, 2.0**-50), 24, "A1")  # word 6
        b.s(_q(h.utc_a0_s, 2.0**-30), 32, "A0")  # words 7-8
        b.u(_q(h.utc_tow_s, 2.0**12), 8, "tot")  # word 8
        b.u(h.utc_wnt % 256, 8, "WNt")
        b.s(h.leap_s, 8, "delta tLS")  # word 9
        b.u(h.utc_wnf % 256, 8, "WNLSF")
        b.u(h.utc_dn, 8, "DN")
        b.s(h.utc_lsf, 8, "delta tLSF")  # word 10
        b.u(0, 14, "reserved")
        b.u(0, 2, "t")
    else:
        raise ValueError(f"subframe {subframe_id}: only 1, 2, 3 and 4 page 18 are encoded")
    return b.words()


def lnav_sfrbx_dwrds(data: Sequence[int]) -> list[int]:
    """Source data words of a subframe -> the 10 RXM-SFRBX ``dwrd`` values (parity, t bits,
    the u-blox word form)."""
    return sfrbx_gps_dwrds(lnav_transmitted_words(data))


def encode_rxm_sfrbx(sv_id: int, dwrds: Sequence[int], chn: int = 0,
                     gnss_id: int = GNSS_ID_GPS, freq_id: int = 0) -> bytes:
    """RXM-SFRBX (u-blox 8 / M8 receiver description, protocol >= 17: version 2): gnssId, svId,
    reserved, freqId, numWords, chn, version, reserved, then numWords x U4 dwrd."""
    head = struct.pack("<BBBBBBBB", gnss_id, sv_id, 0, freq_id, len(dwrds), chn, 2, 0)
    return frame(*RXM_SFRBX, head + struct.pack(f"<{len(dwrds)}I", *dwrds))


# ------------------------------------------------------------------ decoder

_KNOWN = {RXM_RAWX: "RXM-RAWX", NAV_PVT: "NAV-PVT", NAV_SAT: "NAV-SAT", NAV_CLOCK: "NAV-CLOCK",
          AID_HUI: "AID-HUI", NAV_TIMEGPS: "NAV-TIMEGPS", NAV_DOP: "NAV-DOP",
          NAV_STATUS: "NAV-STATUS", NAV_VELNED: "NAV-VELNED"}


# frames of the rover's stream the decoder checks and accepts but does not decode (``feed``
# returns None, ``accepted`` and ``by_type`` count them, ``rejected`` does not)
_IGNORED = {RXM_SFRBX: "RXM-SFRBX"}


def _ignored_ok(key: tuple[int, int], payload: bytes) -> bool:
    """RXM-SFRBX: 8 header bytes, then numWords (byte 4) x 4 bytes."""
    return len(payload) >= 8 and len(payload) == 8 + 4 * payload[4]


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
    (RAWX numMeas disagrees with the payload).  RXM-SFRBX (the receiver's own subframes) is
    accepted and ignored: counted in ``accepted`` and ``by_type``, ``feed`` returns None."""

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
        if key in _IGNORED:  # valid and expected, not decoded: accepted, counted, no message
            if not _ignored_ok(key, data[6:-2]):
                self._reject("bad_length")
                return None
            self.accepted += 1
            self.by_type[_IGNORED[key]] += 1
            return None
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
    return _KNOWN.get(key) or _IGNORED.get(key) or _ANSWERS.get(key)
