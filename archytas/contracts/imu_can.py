"""IMU-on-CAN wire contract: the DBC file beside this module, and the one codec that the IMU
emulator (producer) and the navigation computer (consumer) share.

Link: classic CAN 2.0A, 11-bit identifiers, DLC 8, 1 Mbit/s.  Every sample is seven frames, sent in
identifier order at the IMU rate (100-400 Hz, scenario ``imu.rate_hz``, 200 Hz default):

| id | message | content (fixed point, little-endian) |
| --- | --- | --- |
| 0x170 | IMU_TIME | GPS week (12 bit) + time of week (40 bit, 1 us): the sample time |
| 0x171 | IMU_ACCEL_XY | specific force X, Y: int24, 2e-5 m/s^2, +-167.77 m/s^2 |
| 0x172 | IMU_RATE_XY | body rate p, q: int24, 1e-6 rad/s, +-8.39 rad/s |
| 0x173 | IMU_ACCEL_RATE_Z | specific force Z (int24, 2e-5 m/s^2), body rate r (int24, 1e-6 rad/s) |
| 0x174 | IMU_INCL | inclinometer roll (+-pi), pitch (+-pi/2): int24, 1e-6 rad |
| 0x175 | IMU_HEADING | magnetic heading uint24 1e-6 rad [0, 2pi), sigma uint16 1e-4 rad, valid |
| 0x176 | IMU_STATUS | grade, temperature int16 0.01 degC, valid/saturation/BIT flags, rate Hz |

Protection (AUTOSAR E2E profile 1 style, on every frame): byte 0 = CRC-8 SAE J1850 (poly 0x1D,
init 0xFF, xor-out 0xFF) over the identifier (low byte, high byte) then bytes 1..7; bits 8..11 =
rolling counter, the sample number mod 16, the same in all seven frames of a sample.  Identifier
in the CRC (E2E "data ID") catches a frame whose identifier was corrupted into another valid one.

Why rates and specific force rather than delta-angle/delta-velocity: the seed's INS takes the body
rates p, q, r into Poisson's equation (seed eq. 2.33) and specific force into the body-to-tangent
transform (seed eq. 2.34); the nav computer's ``ImuSample`` carries the same.  What a delta output
buys, an integral without accumulated quantisation error, the emulator keeps by carrying each
quantisation residual into the next sample (``emulators.imu_can.model``), and the sample time on
every sample gives the interval, so delta = rate x interval.  24-bit fields keep the wire
quantisation far below a navigation-grade IMU's noise (2e-6 rad/s/sqrt(Hz) is 0.4 deg/h/sqrt(Hz)
here vs. 1 urad/s per LSB).

Bus load (classic CAN, 11-bit id, 8 data bytes: 111 bits without stuff bits, SOF to the 3-bit
intermission; 135 bits with worst-case stuffing, Davis et al. 2007, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", 55 + 10 x 8 for standard frames; the
exact stuffed length of a real frame is ``can_frame_bits``; 117.5 bits on average measured by the
node in the half-doublet run):

| rate | frames/s | bits/s (117.5 b/frame) | load of 1 Mbit/s | worst case (135 b/frame) |
| --- | --- | --- | --- | --- |
| 200 Hz (default) | 1400 | 164.5 kbit/s | 16.4 % | 18.9 % |
| 400 Hz | 2800 | 329 kbit/s | 32.9 % | 37.8 % |

Decoder error policy (pyubx2's habit made explicit): ``ImuCanDecoder.feed`` never raises; every
frame it does not use is counted by reason in ``.rejected`` (a ``collections.Counter``):

- ``unknown_id``: identifier not in the DBC (29-bit identifiers included)
- ``bad_frame``: remote, error or CAN-FD frame
- ``wrong_dlc``: DLC other than 8
- ``bad_crc``: CRC-8 mismatch
- ``out_of_range``: CRC-valid frame whose value lies outside the DBC range
- ``duplicate``: a frame of an identifier already held for the same sample, or of the last
  sample emitted
- ``out_of_order``: a frame of an older sample (counter behind), or a whole sample whose time does
  not increase (its frames)
- ``incomplete``: frames of a sample abandoned because a newer sample began before all seven
  frames of it arrived (its frames)
- ``time_jump``: a complete sample more than 0.2 s (``TIME_JUMP_CONFIRM_S``) after the last one
  that the next complete sample did not confirm (held until then; if confirmed both are
  emitted, the second on the next ``feed`` -- ``flush()`` returns it at the end of a stream):
  a corrupted time frame that passed the CRC must not put the sample clock in the future
- ``counter_jump``: a discontinuity, counted once per event (not per frame): a sample whose counter
  is not the previous sample's + 1, or whose time step exceeds 1.5 sample intervals (a wrap of 16
  lost samples).  The sample itself is accepted; ``.lost_samples`` counts the samples missing
  between the two, from the sample times (``round(dt x rate) - 1``, rate from IMU_STATUS; from
  the counter if the rate field is 0), so it is exact for any gap, a counter cycle included.

Counter restart (a transmitter reset, or the ``counter_reset`` fault): the sample time travels
in every sample, so the counter need not be trusted to order samples, only to group frames and
flag discontinuities.  Frames whose counter is behind (or equal to the last sample's) are held
aside as a candidate sample instead of being dropped at once; if all seven frames of that
counter arrive and their sample time is later than the last sample's, the sample is accepted
(``.resyncs`` += 1, one ``counter_jump``, no sample lost); otherwise (a stale copy, a reordered
frame) its frames are rejected as ``out_of_order`` / ``duplicate`` when a newer sample starts or
when the candidate completes with an old time.  A real receiver does the same with the
AUTOSAR E2E state machine's resync after a counter jump; here the sample time makes it
immediate, where a counter-only check dropped the samples until the counter passed the old
value (phase 1: four samples after a reset).

Fast path: ``ImuCanDecoder()`` unpacks with code compiled from the DBC at load time
(``ImuCanDecoder(fast=False)`` keeps cantools' ``decode``: the reference, proven identical);
``ImuFrameEncoder`` packs likewise (``encode_sample`` is the cantools reference, proven
byte-identical).  See "fast codec compiled from the DBC" below.

``.accepted`` counts frames used in emitted samples and ``.samples`` the samples emitted; with
``.pending`` the frames held (the sample being assembled and a candidate),
``frames_fed == accepted + pending + sum(rejected) - rejected['counter_jump']``.
"""

from __future__ import annotations

import collections
import functools
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import can
import cantools
from cantools.database.can import Database

from archytas.gpstime import SECONDS_PER_WEEK

DBC_PATH = Path(__file__).with_name("imu_can.dbc")
BITRATE_BPS = 1_000_000
US_PER_WEEK = int(SECONDS_PER_WEEK) * 1_000_000
WEEK_MODULUS = 4096  # 12-bit week on the wire (the full week number, valid to 2058)

ID_TIME = 0x170
ID_ACCEL_XY = 0x171
ID_RATE_XY = 0x172
ID_ACCEL_RATE_Z = 0x173
ID_INCL = 0x174
ID_HEADING = 0x175
ID_STATUS = 0x176
FRAME_IDS = (ID_TIME, ID_ACCEL_XY, ID_RATE_XY, ID_ACCEL_RATE_Z, ID_INCL, ID_HEADING, ID_STATUS)
FRAMES_PER_SAMPLE = len(FRAME_IDS)
COUNTER_MODULUS = 16
TIME_JUMP_CONFIRM_S = 0.2  # a forward time jump beyond this needs the next sample to confirm it

# wire resolution (LSB) of each quantity, as in the DBC
ACCEL_LSB_MPS2 = 2e-5
RATE_LSB_RADPS = 1e-6
ANGLE_LSB_RAD = 1e-6
HEADING_SIGMA_LSB_RAD = 1e-4
TEMPERATURE_LSB_C = 0.01
TIME_LSB_S = 1e-6
ACCEL_MAX_MPS2 = 167.77214
RATE_MAX_RADPS = 8.388607

# IMU_STATUS.IMU_GRADE codes (the VAL_ table of the DBC; scenario.IMU_GRADES names)
GRADE_CODES = {"thesis-1994": 0, "consumer-mems": 1, "industrial": 2, "tactical": 3,
               "navigation": 4}
GRADE_NAMES = {v: k for k, v in GRADE_CODES.items()}

Vec3 = tuple[float, float, float]


def load_db(path: str | Path = DBC_PATH) -> Database:
    """The IMU DBC as a cantools database (a fresh object each call)."""
    return cast(Database, cantools.database.load_file(str(path), strict=True))  # a .dbc is CAN


@functools.lru_cache(maxsize=1)
def _shared_db() -> Database:
    return load_db()


# ------------------------------------------------------------------------------------ CRC-8

def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_J1850_TABLE = _crc8_table(0x1D)
# two bytes per lookup: _J1850_PAIR[(b1 | b2 << 8) ^ crc] = T[T[crc ^ b1] ^ b2] (the fast codec)
_J1850_PAIR = tuple(_J1850_TABLE[_J1850_TABLE[i & 0xFF] ^ (i >> 8)] for i in range(65536))


def crc8_j1850(data: bytes | bytearray, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xor-out 0xFF, not reflected (check "123456789" =
    0x4B)."""
    crc = init
    t = _J1850_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ xor_out


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """The frame's protection byte: CRC-8 J1850 over id (lo, hi) + data bytes 1..7."""
    crc = 0xFF
    t = _J1850_TABLE
    crc = t[crc ^ (arbitration_id & 0xFF)]
    crc = t[crc ^ ((arbitration_id >> 8) & 0xFF)]
    for b in data[1:8]:
        crc = t[crc ^ b]
    return crc ^ 0xFF


# ------------------------------------------------------------------------------- the sample

@dataclass(frozen=True)
class ImuWireSample:
    """Everything one IMU sample carries on the wire (body axes forward-right-down)."""

    sample_time_s: float  # GPS seconds since the GPS epoch (week*604800 + tow), bench clock
    accel_body_mps2: Vec3  # specific force (seed eq. 2.32), sensor output
    gyro_body_radps: Vec3  # angular rate w.r.t. inertial space, sensor output
    incl_roll_rad: float  # inclinometer: roll of the apparent vertical (seed III.C.1)
    incl_pitch_rad: float
    heading_rad: float  # magnetometer-derived true heading, [0, 2pi)
    temperature_c: float = 25.0
    heading_sigma_rad: float = 0.0
    heading_valid: bool = True
    accel_valid: bool = True
    gyro_valid: bool = True
    incl_valid: bool = True
    accel_saturated: bool = False
    gyro_saturated: bool = False
    incl_saturated: bool = False
    bit_fail: bool = False
    rate_hz: int = 200
    grade: str = "tactical"
    counter: int = 0  # the rolling counter it travelled with (set by the decoder)

    @property
    def status_ok(self) -> bool:
        return (self.accel_valid and self.gyro_valid and self.incl_valid and not self.bit_fail
                and not self.accel_saturated and not self.gyro_saturated)


def split_gps_seconds(t_s: float) -> tuple[int, int]:
    """GPS seconds -> (week, time of week in whole microseconds), rounded to the wire's 1 us."""
    t_us = round(t_s * 1_000_000)
    return t_us // US_PER_WEEK, t_us % US_PER_WEEK


def _signal_values(s: ImuWireSample, counter: int) -> dict[int, dict[str, float | int]]:
    week, tow_us = split_gps_seconds(s.sample_time_s)
    c = counter % COUNTER_MODULUS
    ax, ay, az = s.accel_body_mps2
    gx, gy, gz = s.gyro_body_radps
    return {
        ID_TIME: {"TIME_CRC": 0, "TIME_COUNTER": c, "GPS_WEEK": week % WEEK_MODULUS,
                  "GPS_TOW": tow_us * TIME_LSB_S},
        ID_ACCEL_XY: {"ACCEL_XY_CRC": 0, "ACCEL_XY_COUNTER": c, "ACCEL_X": ax, "ACCEL_Y": ay},
        ID_RATE_XY: {"RATE_XY_CRC": 0, "RATE_XY_COUNTER": c, "RATE_X": gx, "RATE_Y": gy},
        ID_ACCEL_RATE_Z: {"Z_CRC": 0, "Z_COUNTER": c, "ACCEL_Z": az, "RATE_Z": gz},
        ID_INCL: {"INCL_CRC": 0, "INCL_COUNTER": c, "INCL_ROLL": s.incl_roll_rad,
                  "INCL_PITCH": s.incl_pitch_rad},
        ID_HEADING: {"HEADING_CRC": 0, "HEADING_COUNTER": c, "HEADING": s.heading_rad,
                     "HEADING_SIGMA": s.heading_sigma_rad, "HEADING_VALID": int(s.heading_valid)},
        ID_STATUS: {
            "STATUS_CRC": 0, "STATUS_COUNTER": c, "IMU_GRADE": GRADE_CODES[s.grade],
            "TEMPERATURE": s.temperature_c, "ACCEL_VALID": int(s.accel_valid),
            "GYRO_VALID": int(s.gyro_valid), "INCL_VALID": int(s.incl_valid),
            "ACCEL_SATURATED": int(s.accel_saturated), "GYRO_SATURATED": int(s.gyro_saturated),
            "INCL_SATURATED": int(s.incl_saturated), "BIT_FAIL": int(s.bit_fail),
            "SAMPLE_RATE": int(s.rate_hz),
        },
    }


def encode_sample(sample: ImuWireSample, counter: int,
                  db: Database | None = None) -> list[can.Message]:
    """The seven frames of one sample, in identifier order, ``timestamp`` = the sample time.

    The REFERENCE encoder: cantools ``encode(strict=True)``; a value outside its DBC range raises
    ``cantools.database.EncodeError`` (the emulator saturates and flags before encoding).  The hot
    path uses ``ImuFrameEncoder`` (compiled from the same DBC, proven byte-identical).
    """
    db = db or _shared_db()
    out = []
    for fid, values in _signal_values(sample, counter).items():
        data = bytearray(db.get_message_by_frame_id(fid).encode(values, strict=True))
        data[0] = frame_crc(fid, data)
        out.append(can.Message(timestamp=sample.sample_time_s, arbitration_id=fid,
                               is_extended_id=False, dlc=8, data=data, is_rx=False))
    return out


# ------------------------------------------------------------- fast codec compiled from the DBC
#
# cantools stays the reference codec and the DBC the contract; for the 200-400 Hz hot path the
# per-message packing and unpacking is generated as plain Python integer arithmetic FROM the
# cantools database at load time (start bit, length, sign, scale, offset, minimum, maximum and
# choices read from cantools' Signal objects, nothing hand-copied), with cantools' own
# conversions reproduced operation by operation:
#   encode: raw = round(v) (IdentityConversion), round((v - offset) / scale) (LinearConversion),
#           divmod then round (LinearIntegerConversion); strict range check as cantools'
#           ``_assert_signal_values_valid``: v in [minimum - |scale| 1e-6, maximum + |scale| 1e-6]
#           unless the raw value is one of the signal's choices; EncodeError otherwise.  (For NaN
#           and +-inf cantools itself raises ValueError / OverflowError from ``round``; the fast
#           path raises EncodeError: both refuse.)
#   decode: raw * scale + offset (the raw int for IdentityConversion), choices not decoded.
# A message with a big-endian, float or multiplexed signal (none today) is not compiled: it
# falls back to cantools.  tests/imu/test_imu_fastcodec.py proves byte-identical frames against
# ``encode_sample`` (cantools strict) over random in-range samples, identical refusals out of
# range, and identical decodes on random payloads.

# the source of every signal in the generated encoder (names are the generated function's
# arguments); the reference encoder's ``_signal_values`` says the same thing in dict form
_ENCODE_ARGS = ("c", "t_s", "ax", "ay", "az", "gx", "gy", "gz", "roll", "pitch", "heading", "hsig",
                "hvalid", "temp", "grade", "avalid", "gvalid", "ivalid", "asat", "gsat", "isat",
                "bitfail", "rate")
_ENCODE_SOURCES = {
    "TIME_COUNTER": "c", "GPS_WEEK": "week % WEEK_MODULUS", "GPS_TOW": "tow_us * TIME_LSB_S",
    "ACCEL_XY_COUNTER": "c", "ACCEL_X": "ax", "ACCEL_Y": "ay",
    "RATE_XY_COUNTER": "c", "RATE_X": "gx", "RATE_Y": "gy",
    "Z_COUNTER": "c", "ACCEL_Z": "az", "RATE_Z": "gz",
    "INCL_COUNTER": "c", "INCL_ROLL": "roll", "INCL_PITCH": "pitch",
    "HEADING_COUNTER": "c", "HEADING": "heading", "HEADING_SIGMA": "hsig",
    "HEADING_VALID": "int(hvalid)",
    "STATUS_COUNTER": "c", "IMU_GRADE": "grade", "TEMPERATURE": "temp",
    "ACCEL_VALID": "int(avalid)", "GYRO_VALID": "int(gvalid)", "INCL_VALID": "int(ivalid)",
    "ACCEL_SATURATED": "int(asat)", "GYRO_SATURATED": "int(gsat)", "INCL_SATURATED": "int(isat)",
    "BIT_FAIL": "int(bitfail)", "SAMPLE_RATE": "int(rate)",
}
# what the decoder keeps of each frame, in this order (CRC and counter are read from bytes 0, 1)
DECODE_FIELDS = {
    ID_TIME: ("GPS_WEEK", "GPS_TOW"),
    ID_ACCEL_XY: ("ACCEL_X", "ACCEL_Y"),
    ID_RATE_XY: ("RATE_X", "RATE_Y"),
    ID_ACCEL_RATE_Z: ("ACCEL_Z", "RATE_Z"),
    ID_INCL: ("INCL_ROLL", "INCL_PITCH"),
    ID_HEADING: ("HEADING", "HEADING_SIGMA", "HEADING_VALID"),
    ID_STATUS: ("IMU_GRADE", "TEMPERATURE", "ACCEL_VALID", "GYRO_VALID", "INCL_VALID",
                "ACCEL_SATURATED", "GYRO_SATURATED", "INCL_SATURATED", "BIT_FAIL", "SAMPLE_RATE"),
}


def _message_positional() -> bool:
    import inspect

    names = list(inspect.signature(can.Message.__init__).parameters)[1:11]
    return names == ["timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                     "is_error_frame", "channel", "dlc", "data", "is_fd", "is_rx"]


_MESSAGE_POSITIONAL = _message_positional()


def _crc_after_id(fid: int) -> int:
    t = _J1850_TABLE
    return t[t[0xFF ^ (fid & 0xFF)] ^ ((fid >> 8) & 0xFF)]


def _compilable(message) -> bool:
    if message.is_multiplexed() or int(message.length) != 8:
        return False
    return all(s.byte_order == "little_endian" and not s.is_float and not s.multiplexer_ids
               for s in message.signals)


def _conversion_kind(sg) -> str:
    """Which cantools conversion a signal has, decided as cantools' factory decides it."""
    scale, offset = sg.scale, sg.offset
    if scale == 1 and offset == 0:
        return "identity"
    if float(scale).is_integer() and float(offset).is_integer():
        return "linear_int"
    return "linear"


_INT_SOURCES = re.compile(r"int\(\w+\)|week % WEEK_MODULUS")  # int by construction


def _raw_expr(sg, v: str, expr: str = "") -> str:
    kind = _conversion_kind(sg)
    if kind == "identity":
        return v if _INT_SOURCES.fullmatch(expr) else f"round({v})"  # round(int) is the int
    if kind == "linear_int":
        return f"_lin_int_raw({v}, {int(sg.offset)!r}, {int(sg.scale)!r})"
    if sg.offset == 0 and isinstance(sg.offset, int):  # v - 0 is v exactly (cantools subtracts)
        return f"round({v} / {sg.scale!r})"
    return f"round(({v} - {sg.offset!r}) / {sg.scale!r})"


def _raw_fits(sg, lo, hi, rmin: int, rmax: int, ns: dict) -> bool:
    """True when every value that passes the range check [lo, hi] has a raw value inside the
    field (the raw-width check can be left out): the conversion is monotonic, so the ends say."""
    if lo is None or hi is None:
        return False
    f = eval(f"lambda v: {_raw_expr(sg, 'v')}", ns)  # noqa: S307 -- built from the DBC only
    try:
        ends = (f(lo), f(hi))
    except (ValueError, OverflowError):
        return False
    return rmin <= min(ends) and max(ends) <= rmax


def _lin_int_raw(v, offset: int, scale: int) -> int:  # cantools LinearIntegerConversion
    raw = v - offset
    q, rem = divmod(raw, scale)
    return round(q if rem == 0 else raw / scale)


class ImuFrameEncoder:
    """The seven frames of a sample, packed by code generated from the DBC (see above).

    ``payloads(counter, t_s, ax, ..., rate)`` -> seven bytearrays (CRC in byte 0), argument order
    ``_ENCODE_ARGS``; ``messages(...)`` the same as ``can.Message`` objects (timestamp = t_s);
    ``encode(sample, counter)`` -> ``can.Message`` list, a drop-in for
    ``encode_sample``.  Out-of-range values raise ``cantools.database.EncodeError``."""

    def __init__(self, db: Database | None = None) -> None:
        db = db or _shared_db()
        msgs = [db.get_message_by_frame_id(fid) for fid in FRAME_IDS]
        if not all(_compilable(m) for m in msgs):
            raise ValueError("IMU DBC has a message the fast encoder cannot compile")
        ns: dict = {"EncodeError": cantools.database.EncodeError, "T": _J1850_TABLE,
                    "US_PER_WEEK": US_PER_WEEK, "WEEK_MODULUS": WEEK_MODULUS,
                    "TIME_LSB_S": TIME_LSB_S, "_lin_int_raw": _lin_int_raw}
        src = [f"def _payloads({', '.join(_ENCODE_ARGS)}):",
               "    c = c % 16",
               "    t_us = round(t_s * 1000000)",
               "    week = t_us // US_PER_WEEK",
               "    tow_us = t_us % US_PER_WEEK"]
        done: dict[tuple, str] = {}  # the same source packed the same way (the counters): once
        for m in msgs:
            fid = m.frame_id
            terms = []
            for sg in m.signals:
                if sg.name.endswith("_CRC"):
                    continue  # byte 0, filled below
                expr = _ENCODE_SOURCES[sg.name]
                key = (expr, sg.start, sg.length, sg.is_signed, sg.scale, sg.offset, sg.minimum,
                       sg.maximum, tuple(sorted(sg.choices)) if sg.choices else None)
                if key in done:
                    terms.append(done[key])
                    continue
                var = f"v_{sg.name}"
                src.append(f"    {var} = {expr}")
                raw = _raw_expr(sg, var, expr)
                tol = abs(sg.conversion.scale) * 1e-6
                lo = None if sg.minimum is None else sg.minimum - tol
                hi = None if sg.maximum is None else sg.maximum + tol
                cond = (f"{lo!r} <= {var} <= {hi!r}" if lo is not None and hi is not None
                        else f"{lo!r} <= {var}" if lo is not None
                        else f"{var} <= {hi!r}" if hi is not None else None)
                msg = (f"signal \"{sg.name}\" of message \"{m.name}\" outside "
                       f"[{sg.minimum}, {sg.maximum}]: ")
                if sg.choices:
                    ns[f"CH_{sg.name}"] = frozenset(sg.choices)
                    src.append(f"    r = {raw}")
                    if cond:
                        src.append(f"    if r not in CH_{sg.name} and not ({cond}):")
                        src.append(f"        raise EncodeError({msg!r} + repr({var}))")
                else:
                    if cond:
                        src.append(f"    if not ({cond}):")
                        src.append(f"        raise EncodeError({msg!r} + repr({var}))")
                    src.append(f"    r = {raw}")
                mask = (1 << sg.length) - 1
                rmin = -(1 << (sg.length - 1)) if sg.is_signed else 0
                rmax = (1 << (sg.length - 1)) - 1 if sg.is_signed else mask
                if not _raw_fits(sg, lo, hi, rmin, rmax, ns):
                    src.append(f"    if not ({rmin} <= r <= {rmax}):")
                    src.append(f"        raise EncodeError({sg.name!r} + ' raw value ' + repr(r) + "
                               f"' does not fit')")
                term = f"p_{sg.name}"
                src.append(f"    {term} = (r & {mask}) << {sg.start}" if sg.is_signed or sg.start
                           else f"    {term} = r")
                done[key] = term
                terms.append(term)
            k = _crc_after_id(fid)
            src.append(f"    acc = {' | '.join(terms) if terms else '0'}  # {m.name}")
            src.append(f"    x = U[((acc >> 8) & 65535) ^ {k}]")
            src.append("    x = U[((acc >> 24) & 65535) ^ x]")
            src.append("    x = U[((acc >> 40) & 65535) ^ x]")
            src.append("    x = T[(acc >> 56) ^ x]")
            src.append(f"    f{fid} = bytearray((acc | (x ^ 255)).to_bytes(8, 'little'))")
        body = src[1:]
        src.append(f"    return ({''.join(f'f{m.frame_id}, ' for m in msgs)})")
        # the same body once more, returning the can.Message objects (the node's hot path)
        src.append(f"def _messages({', '.join(_ENCODE_ARGS)}):")
        src += body
        if _MESSAGE_POSITIONAL:  # python-can's own parameter order (checked): no keyword parsing
            src.append("    return [" + ", ".join(
                f"M(t_s, {m.frame_id}, False, False, False, None, 8, f{m.frame_id}, False, False)"
                for m in msgs) + "]")
        else:
            src.append("    return [" + ", ".join(
                f"M(timestamp=t_s, arbitration_id={m.frame_id}, is_extended_id=False, dlc=8, "
                f"data=f{m.frame_id}, is_rx=False)" for m in msgs) + "]")
        ns["U"] = _J1850_PAIR
        ns["M"] = can.Message
        exec("\n".join(src), ns)  # noqa: S102 - code generated from the DBC, not from input
        self.source = "\n".join(src)
        self.payloads = ns["_payloads"]
        self.messages = ns["_messages"]  # same arguments -> list of can.Message, timestamp t_s

    def encode(self, sample: ImuWireSample, counter: int) -> list[can.Message]:
        s = sample
        ax, ay, az = s.accel_body_mps2
        gx, gy, gz = s.gyro_body_radps
        p = self.payloads(counter, s.sample_time_s, ax, ay, az, gx, gy, gz, s.incl_roll_rad,
                          s.incl_pitch_rad, s.heading_rad, s.heading_sigma_rad, s.heading_valid,
                          s.temperature_c, GRADE_CODES[s.grade], s.accel_valid, s.gyro_valid,
                          s.incl_valid, s.accel_saturated, s.gyro_saturated, s.incl_saturated,
                          s.bit_fail, s.rate_hz)
        return messages_of(s.sample_time_s, p)


def messages_of(sample_time_s: float, payloads) -> list[can.Message]:
    """The seven ``can.Message`` of one sample's payloads (identifier order)."""
    msg = can.Message
    return [msg(timestamp=sample_time_s, arbitration_id=fid, is_extended_id=False, dlc=8,
                data=d, is_rx=False) for fid, d in zip(FRAME_IDS, payloads, strict=False)]


def _compile_decoder(message, fields: tuple[str, ...]):
    """A function payload (as a little-endian int) -> tuple of ``fields`` (cantools' decode,
    decode_choices=False), or
    None when a CRC-valid value lies outside the DBC range (the decoder's ``out_of_range``).
    Range checks that no raw value can fail are left out.  None if not compilable."""
    if not _compilable(message):
        return None
    by_name = {s.name: s for s in message.signals}
    src = ["def _dec(x):"]
    checks = []
    for sg in message.signals:
        if sg.name not in fields and (sg.minimum is None or sg.maximum is None):
            continue
        mask = (1 << sg.length) - 1
        var = f"v_{sg.name}"
        src.append(f"    {var} = (x >> {sg.start}) & {mask}")
        if sg.is_signed:
            sign = 1 << (sg.length - 1)
            src.append(f"    if {var} & {sign}:")
            src.append(f"        {var} -= {sign << 1}")
        kind = _conversion_kind(sg)
        if kind != "identity":
            src.append(f"    {var} = {var} * {sg.scale!r} + {sg.offset!r}")
        if sg.minimum is not None and sg.maximum is not None:
            lo, hi = sg.minimum - 1e-9, sg.maximum + 1e-9
            rmin = -(1 << (sg.length - 1)) if sg.is_signed else 0
            rmax = (1 << (sg.length - 1)) - 1 if sg.is_signed else mask
            ends = [r if kind == "identity" else r * sg.scale + sg.offset for r in (rmin, rmax)]
            if not (min(ends) >= lo and max(ends) <= hi):  # some raw value can fail the check
                checks.append(f"{var} < {lo!r} or {var} > {hi!r}")
    for c in checks:
        src.append(f"    if {c}:")
        src.append("        return None")
    src.append(f"    return ({''.join(f'v_{n}, ' for n in fields)})")
    for n in fields:
        if n not in by_name:
            raise ValueError(f"signal {n} not in message {message.name}")
    ns: dict = {}
    exec("\n".join(src), ns)  # noqa: S102 - code generated from the DBC, not from input
    return ns["_dec"]


# --------------------------------------------------------------------------------- decoding

class ImuCanDecoder:
    """Assembles ``ImuWireSample``s from frames; never raises; counts what it rejects.

    ``fast=True`` (default) unpacks with code compiled from the DBC signals of ``db`` (any object
    with cantools' ``get_message_by_frame_id``); ``fast=False`` uses cantools' ``decode`` (the
    reference; both give identical samples and counts).

    Grouping and counters (module doc): frames of the current sample join it; a frame with a
    counter ahead starts a new sample (the unfinished one is ``incomplete``); a frame whose
    counter is behind the current or last sample (or equal to the last one) is held aside as a
    candidate: if all seven frames of that counter arrive and their sample time is later than the
    last sample's, the sample is accepted (a transmitter whose counter restarted: a resync,
    ``.resyncs`` and one ``counter_jump``); otherwise its frames are rejected as
    ``out_of_order`` / ``duplicate`` when a newer sample starts or the candidate completes stale.
    Loss is counted from the sample times (``round(dt * rate) - 1``, rate from IMU_STATUS), the
    counter when the rate is 0.
    """

    def __init__(self, db: Database | None = None, fast: bool = True) -> None:
        self._db = db or load_db()
        self._msgs = {fid: self._db.get_message_by_frame_id(fid) for fid in FRAME_IDS}
        self._limits = {
            fid: [(sg.name, sg.minimum, sg.maximum) for sg in m.signals
                  if sg.minimum is not None and sg.maximum is not None]
            for fid, m in self._msgs.items()
        }
        self._crc_k = {fid: _crc_after_id(fid) for fid in FRAME_IDS}
        self._dec = {}
        for fid, m in self._msgs.items():
            f = _compile_decoder(m, DECODE_FIELDS[fid]) if fast else None
            self._dec[fid] = f if f is not None else functools.partial(self._reference_decode, fid)
        self.fast = fast
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.samples = 0
        self.lost_samples = 0
        self.frames_fed = 0
        self.resyncs = 0
        self._group: dict[int, tuple] = {}
        self._group_counter: int | None = None
        self._shadow: dict[int, tuple[tuple, str]] = {}
        self._shadow_counter: int | None = None
        self._last_counter: int | None = None
        self._last_time_s: float | None = None
        self._last_rate_hz: int | None = None
        # a sample far ahead, awaiting confirmation
        self._jump: tuple[dict, int, float] | None = None
        self._ready: collections.deque[ImuWireSample] = collections.deque()

    def _reference_decode(self, fid: int, x: int) -> tuple | None:
        # decode_choices=False: every value is a number
        values = cast(dict[str, Any], self._msgs[fid].decode(x.to_bytes(8, "little"),
                                                             decode_choices=False))
        for name, lo, hi in self._limits[fid]:
            v = values[name]
            if v < lo - 1e-9 or v > hi + 1e-9:
                return None
        return tuple(values[n] for n in DECODE_FIELDS[fid])

    @property
    def pending(self) -> int:
        return len(self._group) + len(self._shadow) + (FRAMES_PER_SAMPLE if self._jump else 0)

    def feed(self, msg: can.Message) -> ImuWireSample | None:
        self.frames_fed += 1
        waiting = bool(self._ready)  # a confirmed time jump decoded two samples: one per call
        try:
            out = self._feed(msg)
        except Exception:  # noqa: BLE001 - the policy is "never raise"; count it instead
            self.rejected["decode_error"] += 1
            out = None
        if waiting:
            if out is not None:
                self._ready.append(out)
            return self._ready.popleft()
        return out

    def _feed(self, msg: can.Message) -> ImuWireSample | None:
        fid = msg.arbitration_id
        dec = self._dec.get(fid)
        if dec is None or msg.is_extended_id:
            self.rejected["unknown_id"] += 1
            return None
        if msg.is_remote_frame or msg.is_error_frame or getattr(msg, "is_fd", False):
            self.rejected["bad_frame"] += 1
            return None
        data = msg.data
        if msg.dlc != 8 or len(data) != 8:
            self.rejected["wrong_dlc"] += 1
            return None
        x = int.from_bytes(data, "little")
        u = _J1850_PAIR
        c = u[((x >> 8) & 0xFFFF) ^ self._crc_k[fid]]
        c = u[((x >> 24) & 0xFFFF) ^ c]
        c = u[((x >> 40) & 0xFFFF) ^ c]
        if _J1850_TABLE[(x >> 56) ^ c] ^ 0xFF != x & 0xFF:
            self.rejected["bad_crc"] += 1
            return None
        values = dec(x)
        if values is None:
            self.rejected["out_of_range"] += 1
            return None
        counter = (x >> 8) & 0x0F
        gc = self._group_counter
        if counter == gc:
            group = self._group
            if fid in group:
                self.rejected["duplicate"] += 1
                return None
            group[fid] = values
            if len(group) == FRAMES_PER_SAMPLE:
                return self._complete_group()
            return None
        reason = "out_of_order"
        if gc is not None:
            newer = (counter - gc) % COUNTER_MODULUS < COUNTER_MODULUS // 2
        elif self._last_counter is None:
            newer = True
        else:
            ahead = (counter - self._last_counter) % COUNTER_MODULUS
            newer = 0 < ahead < COUNTER_MODULUS // 2
            if ahead == 0:
                reason = "duplicate"
        if newer:
            if self._group:
                self.rejected["incomplete"] += len(self._group)  # a newer sample began
            if self._shadow:
                self._flush_shadow()
            self._group = {fid: values}
            self._group_counter = counter
            return None
        # behind: a stale frame, or the first frames of a transmitter whose counter restarted
        if counter != self._shadow_counter and self._shadow:
            self._flush_shadow()
        self._shadow_counter = counter
        if fid in self._shadow:
            self.rejected[reason] += 1
            return None
        self._shadow[fid] = (values, reason)
        if len(self._shadow) == FRAMES_PER_SAMPLE:
            return self._complete_shadow()
        return None

    def _flush_shadow(self) -> None:
        for _, reason in self._shadow.values():
            self.rejected[reason] += 1
        self._shadow = {}
        self._shadow_counter = None

    def _complete_group(self) -> ImuWireSample | None:
        g, counter = self._group, self._group_counter
        self._group, self._group_counter = {}, None
        week, tow = g[ID_TIME]
        t_s = (int(week) * US_PER_WEEK + round(tow / TIME_LSB_S)) / 1_000_000
        if self._last_time_s is not None and t_s <= self._last_time_s:
            self.rejected["out_of_order"] += FRAMES_PER_SAMPLE
            return None
        return self._confirm_jump(g, cast(int, counter), t_s)  # set with the group's frames

    def _confirm_jump(self, g: dict, counter: int, t_s: float) -> ImuWireSample | None:
        """A sample more than ``TIME_JUMP_CONFIRM_S`` after the last one is held until the next
        complete sample follows it by less than ``TIME_JUMP_CONFIRM_S``: then both are emitted
        (the held one now, the other on the next ``feed``; nothing lost); otherwise the held one
        is dropped as ``time_jump``.  Without this one CRC-valid corrupted time frame (CRC-8
        lets 1 in 256 corrupted frames through) put the sample clock in the future and every
        genuine sample after it was ``out_of_order`` (found by bench/bench_fuzz.py)."""
        held, self._jump = self._jump, None
        if held is not None:
            if 0.0 < t_s - held[2] <= TIME_JUMP_CONFIRM_S:
                first = self._emit(*held)
                self._ready.append(self._emit(g, counter, t_s))
                return first
            self.rejected["time_jump"] += FRAMES_PER_SAMPLE
        if self._last_time_s is not None and t_s - self._last_time_s > TIME_JUMP_CONFIRM_S:
            self._jump = (g, counter, t_s)
            return None
        return self._emit(g, counter, t_s)

    def flush(self) -> list[ImuWireSample]:
        """Samples decoded but not returned yet (a confirmed time jump's second sample)."""
        out = list(self._ready)
        self._ready.clear()
        return out

    def _complete_shadow(self) -> ImuWireSample | None:
        sh, counter = self._shadow, self._shadow_counter
        g = {fid: v for fid, (v, _) in sh.items()}
        week, tow = g[ID_TIME]
        t_s = (int(week) * US_PER_WEEK + round(tow / TIME_LSB_S)) / 1_000_000
        if self._last_time_s is not None and t_s <= self._last_time_s:
            self._flush_shadow()  # a late copy of an old sample: rejected frame by frame
            return None
        self._shadow, self._shadow_counter = {}, None
        if self._group:  # the sample being assembled is older than this one
            self.rejected["incomplete"] += len(self._group)
            self._group, self._group_counter = {}, None
        self.resyncs += 1
        return self._confirm_jump(g, cast(int, counter), t_s)  # set with the group's frames

    def _emit(self, g: dict, counter: int, t_s: float) -> ImuWireSample:
        (grade, temp, a_ok, g_ok, i_ok, a_sat, g_sat, i_sat, bit, rate) = g[ID_STATUS]
        rate_hz = int(rate)
        if self._last_time_s is not None and self._last_counter is not None:
            step = (counter - self._last_counter) % COUNTER_MODULUS
            if rate_hz > 0:
                intervals = (t_s - self._last_time_s) * rate_hz
                if step != 1 or intervals > 1.5:
                    self.rejected["counter_jump"] += 1  # one event per discontinuity
                    self.lost_samples += max(0, round(intervals) - 1)
            elif step != 1:
                self.rejected["counter_jump"] += 1
                self.lost_samples += (step - 1) % COUNTER_MODULUS
        self._last_counter, self._last_time_s, self._last_rate_hz = counter, t_s, rate_hz
        self.accepted += FRAMES_PER_SAMPLE
        self.samples += 1
        ax, ay = g[ID_ACCEL_XY]
        gx, gy = g[ID_RATE_XY]
        az, gz = g[ID_ACCEL_RATE_Z]
        roll, pitch = g[ID_INCL]
        heading, hsig, hvalid = g[ID_HEADING]
        fields = {
            "sample_time_s": t_s,
            "accel_body_mps2": (ax, ay, az),
            "gyro_body_radps": (gx, gy, gz),
            "incl_roll_rad": roll,
            "incl_pitch_rad": pitch,
            "heading_rad": heading,
            "temperature_c": temp,
            "heading_sigma_rad": hsig,
            "heading_valid": bool(hvalid),
            "accel_valid": bool(a_ok),
            "gyro_valid": bool(g_ok),
            "incl_valid": bool(i_ok),
            "accel_saturated": bool(a_sat),
            "gyro_saturated": bool(g_sat),
            "incl_saturated": bool(i_sat),
            "bit_fail": bool(bit),
            "rate_hz": rate_hz,
            "grade": GRADE_NAMES.get(int(grade), "unknown"),
            "counter": counter,
        }
        if not self.fast:
            return ImuWireSample(**fields)
        # the frozen dataclass's __init__ sets 19 fields through object.__setattr__ (~3 us); the
        # fast path fills the instance dict directly: the same object (it has no __post_init__;
        # equality with the constructor's tested in tests/imu/test_imu_fastcodec.py)
        s = _new_object(ImuWireSample)
        s.__dict__.update(fields)
        return s


_new_object = object.__new__


# --------------------------------------------------------------------------------- bus load

def _crc15_table() -> tuple[int, ...]:
    t = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4599) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        t.append(crc)
    return tuple(t)


_CRC15_TABLE = _crc15_table()
_RUNS = re.compile(r"0+|1+")


def _crc15(value: int, n_bits: int) -> int:
    """CAN's CRC-15 (poly 0x4599, init 0) of the n_bits-bit stream ``value`` (MSB first).  Init 0:
    leading zero bits leave the register 0, so the stream is zero-padded to whole bytes."""
    n_bytes = (n_bits + 7) // 8
    crc = 0
    t = _CRC15_TABLE
    for b in value.to_bytes(n_bytes, "big"):
        crc = ((crc << 8) & 0x7FFF) ^ t[((crc >> 7) ^ b) & 0xFF]
    return crc


def can_frame_bits(arbitration_id: int, data: bytes | bytearray) -> int:
    """Exact length on the wire of a classic CAN 2.0A data frame, stuff bits and the 3-bit
    intermission included (ISO 11898-1: stuffing from SOF to the end of the CRC sequence)."""
    dlc = len(data)
    # SOF (0), 11-bit id, RTR IDE r0 (000), DLC, data: one integer, MSB first
    n = 1 + 11 + 3 + 4 + 8 * dlc
    v = (((arbitration_id & 0x7FF) << 7) | (dlc & 0xF))
    v = (v << (8 * dlc)) | int.from_bytes(bytes(data), "big") if dlc else v
    v = (v << 15) | _crc15(v, n)
    n += 15
    # stuffing: after five equal bits a complement bit, which itself starts the next run
    stuffed, carry = 0, 0  # carry: a stuff bit of the next run's value precedes it
    for m in _RUNS.finditer(format(v, f"0{n}b")):
        k = stuffed_in = (m.end() - m.start() + carry) // 5
        stuffed += stuffed_in
        carry = 1 if k and (m.end() - m.start() + carry) % 5 == 0 else 0
    # + CRC delimiter, ACK slot, ACK delimiter, EOF (7), intermission (3)
    return n + stuffed + 1 + 1 + 1 + 7 + 3


WORST_CASE_FRAME_BITS = 135  # 8 data bytes, 11-bit id, worst-case stuffing (Davis et al. 2007)


def bus_load(rate_hz: float, mean_frame_bits: float = WORST_CASE_FRAME_BITS,
             bitrate_bps: int = BITRATE_BPS) -> float:
    """Fraction of the bus the IMU occupies at ``rate_hz`` samples/s."""
    return rate_hz * FRAMES_PER_SAMPLE * mean_frame_bits / bitrate_bps


def wrap_heading_rad(h: float) -> float:
    """[0, 2pi) with values that round up to 2pi on the wire folded to 0."""
    h = math.fmod(h, 2 * math.pi)
    if h < 0:
        h += 2 * math.pi
    return 0.0 if h >= 2 * math.pi else h
