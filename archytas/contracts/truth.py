"""Truth contract: the flight-dynamics node's state, one schema, versioned.

Published on ``keys.TRUTH`` at the flight-dynamics rate (200 Hz default), one sample per Zenoh
put, little-endian binary: ``b"ATRU"``, ``uint16 version``, then the fields below in order
(``int`` -> int32, ``float`` -> float64, vectors -> 3 x float64, ``bool`` -> uint8).

Frames and conventions (units and frames are in the names):
- ``*_ecef_*``: WGS-84 Earth-centred Earth-fixed.
- ``*_enu_*``: local east-north-up at the body reference point (seed II.A.3).
- ``*_body_*``: aircraft body axes forward-right-down (FRD), as JSBSim and the IMU use.
- attitude: aerospace 3-2-1 Euler angles of body w.r.t. local NED; yaw = true heading.
- ``omega_body_radps``: angular rate of body w.r.t. inertial space, in body axes (what a gyro
  senses).  ``specific_force_body_mps2``: non-gravitational acceleration w.r.t. inertial space,
  in body axes (what an accelerometer senses), consistent with the trajectory.
The nav computer never subscribes to truth (enforced by the router's access control).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

TRUTH_SCHEMA_VERSION = 1
MAGIC = b"ATRU"

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class TruthState:
    t_s: float  # simulation time since scenario start
    gps_week: int
    gps_tow_s: float
    # body reference point (centre of gravity)
    lat_rad: float
    lon_rad: float
    alt_m: float  # height above the WGS-84 ellipsoid
    pos_ecef_m: Vec3
    vel_ecef_mps: Vec3
    vel_enu_mps: Vec3
    # GNSS antenna phase centre (body point + lever arm)
    ant_lat_rad: float
    ant_lon_rad: float
    ant_alt_m: float
    ant_pos_ecef_m: Vec3
    ant_vel_ecef_mps: Vec3
    # attitude and rates
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    omega_body_radps: Vec3
    specific_force_body_mps2: Vec3
    accel_enu_mps2: Vec3  # kinematic acceleration of the body point, local level
    # air data and controls (for the autopilot, the report and the inclinometer model)
    airspeed_mps: float
    elevator_norm: float  # -1..1, positive trailing edge down (nose down)
    throttle_norm: float
    on_ground: bool
    phase: int  # flight-plan phase index, see emulators.flight_dynamics.autopilot.Phase


_FIELDS = fields(TruthState)
_CODES = {"int": "i", "float": "d", "bool": "B", "Vec3": "3d"}
_FORMAT = "<4sH" + "".join(_CODES[str(f.type)] for f in _FIELDS)
_STRUCT = struct.Struct(_FORMAT)
TRUTH_SIZE_BYTES = _STRUCT.size


class TruthDecodeError(ValueError):
    """Payload is not a truth sample of the supported version."""


_KINDS = tuple((f.name, str(f.type)) for f in _FIELDS)


def encode_truth(state: TruthState) -> bytes:
    flat: list = []
    for name, kind in _KINDS:  # getattr, not dataclasses.astuple (a deep copy: 40-60 us/sample)
        value = getattr(state, name)
        if kind == "Vec3":
            if len(value) != 3:
                raise ValueError(f"{name} must have 3 components")
            flat.extend(float(v) for v in value)
        elif kind == "bool":
            flat.append(1 if value else 0)
        else:
            flat.append(value)
    return _STRUCT.pack(MAGIC, TRUTH_SCHEMA_VERSION, *flat)


def _flat(state: TruthState) -> list:
    d = state.__dict__
    flat: list = []
    for name, kind in _KINDS:
        v = d[name]
        if kind == "Vec3":
            flat.extend(v)
        elif kind == "bool":
            flat.append(1 if v else 0)
        else:
            flat.append(v)
    return flat


def encode_truth_fast(state: TruthState) -> bytes:
    """``encode_truth`` byte for byte, for the producer of states it built itself (no checks,
    no float conversion: the flight node encodes 100-200 samples per simulated second)."""
    return _STRUCT.pack(MAGIC, TRUTH_SCHEMA_VERSION, *_flat(state))


def csv_line(state: TruthState) -> str:
    """One truth.csv line, exactly what ``csv.writer().writerow(csv_row(state))`` writes."""
    return ",".join(map(repr, _flat(state))) + "\r\n"


def _compile_from_values():
    """``values -> TruthState`` for ``_STRUCT.unpack``'s tuple, generated from the fields: the
    instance's ``__dict__`` built in one literal (what the frozen ``__init__`` builds with one
    ``object.__setattr__`` a field; 200 Hz on five subscribers: 3 us a sample instead of 17)."""
    items, i = [], 2
    for name, kind in _KINDS:
        if kind == "Vec3":
            items.append(f"{name!r}: (v[{i}], v[{i + 1}], v[{i + 2}])")
            i += 3
        elif kind == "bool":
            items.append(f"{name!r}: v[{i}] != 0")
            i += 1
        else:
            items.append(f"{name!r}: v[{i}]")
            i += 1
    src = ("def from_values(v):\n    o = new(TruthState)\n"
           f"    setattr_(o, '__dict__', {{{', '.join(items)}}})\n    return o\n")
    ns: dict[str, Any] = {"TruthState": TruthState, "new": object.__new__,
                          "setattr_": object.__setattr__}
    exec(compile(src, "<truth decoder>", "exec"), ns)  # noqa: S102 -- our own generated source
    return ns["from_values"]


_from_values = _compile_from_values()
_T_S = struct.Struct("<d")
_HEAD = struct.Struct("<4sH")


def _check(payload: bytes) -> None:
    if len(payload) != TRUTH_SIZE_BYTES:
        raise TruthDecodeError(f"truth sample must be {TRUTH_SIZE_BYTES} bytes, got {len(payload)}")
    magic, version = _HEAD.unpack_from(payload)
    if magic != MAGIC:
        raise TruthDecodeError("bad magic")
    if version != TRUTH_SCHEMA_VERSION:
        raise TruthDecodeError(f"unsupported truth schema version {version}")


def decode_truth(payload: bytes) -> TruthState:
    _check(payload)
    return _from_values(_STRUCT.unpack(payload))


def truth_t_s(payload: bytes) -> float:
    """The sample's ``t_s`` alone, with ``decode_truth``'s checks (a recorder needs no more)."""
    _check(payload)
    return float(_T_S.unpack_from(payload, _HEAD.size)[0])


def decode_truth_reference(payload: bytes) -> TruthState:
    """``decode_truth`` field by field, as first written (the tests hold the two equal)."""
    _check(payload)
    values = _STRUCT.unpack(payload)
    it = iter(values[2:])
    kwargs: dict[str, Any] = {}
    for f in _FIELDS:
        t = str(f.type)
        if t == "Vec3":
            kwargs[f.name] = (next(it), next(it), next(it))
        elif t == "bool":
            kwargs[f.name] = bool(next(it))
        else:
            kwargs[f.name] = next(it)
    return TruthState(**kwargs)


def as_array(v: Vec3) -> np.ndarray:
    return np.asarray(v, dtype=float)


# truth.csv columns (run folder); the same names as the schema fields, vectors as _x/_y/_z.
def csv_header() -> list[str]:
    out: list[str] = []
    for f in _FIELDS:
        if str(f.type) == "Vec3":
            out.extend(f"{f.name}_{c}" for c in "xyz")
        else:
            out.append(f.name)
    return out


def csv_row(state: TruthState) -> list[str]:
    out: list[str] = []
    for name, kind in _KINDS:
        value = getattr(state, name)
        if kind == "Vec3":
            out.extend(repr(float(v)) for v in value)
        elif kind == "bool":
            out.append("1" if value else "0")
        else:
            out.append(repr(value))
    return out
