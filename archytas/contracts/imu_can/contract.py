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

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import cast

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


def wrap_heading_rad(h: float) -> float:
    """[0, 2pi) with values that round up to 2pi on the wire folded to 0."""
    h = math.fmod(h, 2 * math.pi)
    if h < 0:
        h += 2 * math.pi
    return 0.0 if h >= 2 * math.pi else h
