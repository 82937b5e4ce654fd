"""Property fuzz of the ground station's telemetry handler (``LiveState.on_mavlink``): every
message type it reads, with any value its MAVLink fields can carry (floats NaN / +-inf / any
float32, integers over their whole C range, any characters), packed and parsed by pymavlink as
on the wire.  Contract: nothing raises, no handler fails (``handler_errors`` stays empty: every
odd value is either shown or dropped and counted in ``rejected``), and the dashboard's
``/state.json`` stays strict JSON (RFC 8259).  Seeded (hypothesis derandomize)."""

from __future__ import annotations

import json
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav

from archytas.scenario import load_scenario
from ground_station.dashboard import state_json
from ground_station.runio import Geometry
from ground_station.telemetry import LiveState

TYPES = ["HEARTBEAT", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT",
         "GPS2_RAW", "ESTIMATOR_STATUS", "LOCAL_POSITION_NED_COV", "NAMED_VALUE_FLOAT",
         "NAMED_VALUE_INT", "STATUSTEXT"]
_INT = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
_UINT = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}
NAMES = [b"SATS_USED", b"SATS_EXCL", b"HPL", b"VPL", b"DGPS_AGE", b"OTHER"]


def _scalar(t: str):
    if t == "float":
        return st.floats(width=32, allow_nan=True, allow_infinity=True)
    if t == "double":
        return st.floats(allow_nan=True, allow_infinity=True)
    if t in _INT:
        n = _INT[t]
        return st.integers(-(1 << (n - 1)), (1 << (n - 1)) - 1)
    if t in _UINT:
        return st.integers(0, (1 << _UINT[t]) - 1)
    if t == "char":
        return st.binary(max_size=1)
    raise AssertionError(t)


def _message(name: str):
    cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")]
    fields = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        alen = lengths[fname]
        if fname == "name" and name.startswith("NAMED_VALUE"):
            fields.append(st.sampled_from(NAMES))
        elif ftype == "char":
            fields.append(st.binary(max_size=alen or 1))
        elif alen:
            fields.append(st.lists(_scalar(ftype), min_size=alen, max_size=alen))
        else:
            fields.append(_scalar(ftype))
    return st.tuples(*fields).map(lambda vals, c=cls: c(*vals))


MESSAGES = st.one_of(*[_message(n) for n in TYPES])
GEO = Geometry.from_scenario(load_scenario("approach"))


def _strict(body: bytes):
    def refuse(c):
        raise ValueError(c)

    return json.loads(body, parse_constant=refuse)


@settings(max_examples=400, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(MESSAGES, min_size=1, max_size=12))
def test_any_field_values_never_break_the_live_picture(msgs):
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mav.MAVLink(None)
    dec.robust_parsing = True
    st_ = LiveState(GEO)
    st_.on_truth(GEO.start_gps_s, (-2.7e6, -4.3e6, 3.8e6))
    for m in msgs:
        for p in dec.parse_buffer(m.pack(enc)) or []:
            st_.on_mavlink(p, 0.0)
    assert st_.health()["handler_errors"] == {}
    _strict(state_json(st_.snapshot()))
    st_.text_line()  # the terminal line formats whatever the picture holds
