"""The fast codec compiled from the DBC: ``ImuFrameEncoder`` (every frame of a sample byte for
byte what cantools' strict encoder writes) and the per-message decoders, generated once from the
signal definitions so the DBC stays the only contract (equality with cantools is tested)."""

from __future__ import annotations

import re

import can
import cantools
from cantools.database.can import Database

from archytas.contracts.imu_can.contract import (
    _J1850_PAIR,
    _J1850_TABLE,
    FRAME_IDS,
    GRADE_CODES,
    ID_ACCEL_RATE_Z,
    ID_ACCEL_XY,
    ID_HEADING,
    ID_INCL,
    ID_RATE_XY,
    ID_STATUS,
    ID_TIME,
    TIME_LSB_S,
    US_PER_WEEK,
    WEEK_MODULUS,
    ImuWireSample,
    _shared_db,
)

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
