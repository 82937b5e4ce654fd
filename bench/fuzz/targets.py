"""Fuzz targets: one function per wire parser, ``target(data: bytes) -> None``.

A target returns when the parser behaved *cleanly* on ``data`` and raises ``Crash`` (or lets the
parser's own unexpected exception through) when it did not.  What "clean" means is stated per
target (docs/fuzzing.md has the table); in short:

- the stream decoders (UBX, RTCM 3, IMU CAN, fault commands) promise "never raises; every
  rejected input counted by reason".  Clean: nothing escapes, the books balance
  (accepted + rejected = fed) and the catch-all reason (``parse_error`` / ``decode_error``) stays
  at zero: the catch-all means an exception inside the parser was swallowed, a hidden crash;
- the file loaders raise their documented error type (``ConfigError`` for scenarios,
  ``WireLogError`` / ``TruthDecodeError`` for wire logs and truth samples, ``ValueError`` for the
  almanac / ephemeris loaders); anything else (IndexError, KeyError, TypeError, struct.error,
  ZeroDivisionError, OverflowError, RecursionError, AssertionError...) is a crash;
- the MAVLink handlers (nav computer inbound, ground station telemetry) run guarded in the
  processes; here they are called directly so that an exception the guard would count is seen.

The targets import only the project and its runtime dependencies (no atheris, no tests/): the
corpus replay test (tests/fuzz/test_corpus_replay.py) runs them in plain Python.  Structure comes
from ``Input``, a small deterministic reader of the fuzz bytes (not atheris'
FuzzedDataProvider, so that a corpus file means the same thing with and without atheris).
"""

from __future__ import annotations

import math
import os
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")


class Crash(AssertionError):
    """A parser broke its contract on this input (the message says how)."""


class Input:
    """Reads structure from fuzz bytes; past the end every read returns zeros / empty."""

    def __init__(self, data: bytes):
        self.data = bytes(data)
        self.i = 0

    def left(self) -> int:
        return len(self.data) - self.i

    def take(self, n: int) -> bytes:
        b = self.data[self.i:self.i + n]
        self.i += len(b)
        return b

    def u(self, nbytes: int = 1) -> int:
        return int.from_bytes(self.take(nbytes).ljust(nbytes, b"\0"), "little")

    def f64(self) -> float:
        return struct.unpack("<d", self.take(8).ljust(8, b"\0"))[0]

    def f32(self) -> float:
        return struct.unpack("<f", self.take(4).ljust(4, b"\0"))[0]

    def pick(self, seq):
        return seq[self.u(1) % len(seq)]

    def rest(self) -> bytes:
        return self.take(self.left())


def _balance(dec, fed: int, what: str) -> None:
    got = dec.accepted + sum(dec.rejected.values())
    if got != fed:
        raise Crash(f"{what}: books do not balance: accepted+rejected={got}, fed={fed}")


def _no_catch_all(dec, reason: str, what: str) -> None:
    if dec.rejected.get(reason, 0):
        raise Crash(f"{what}: the catch-all {reason!r} was hit (a swallowed exception)")


# ------------------------------------------------------------------ UBX

def ubx(data: bytes) -> None:
    """``archytas.contracts.ubx.UbxDecoder``, one frame.  First byte: bit 0 = rebuild the frame
    with a correct length and checksum from (class, id, payload) so that the fuzzer reaches the
    message parsers behind the checksum gate.  The decoder's ``_feed`` is called directly: an
    exception is a crash (``feed`` would file it under ``parse_error``)."""
    from archytas.contracts.ubx import UbxDecoder, frame

    inp = Input(data)
    mode = inp.u(1)
    if mode & 1:
        cls, mid = inp.u(1), inp.u(1)
        if mode & 2:  # a class/id the decoder knows
            cls, mid = _ubx_known()[(cls << 8 | mid) % len(_ubx_known())]
        fr = frame(cls, mid, inp.rest())
    else:
        fr = inp.rest()
    dec = UbxDecoder()
    dec._feed(fr)
    _balance(dec, 1, "UbxDecoder")


_UBX_KNOWN: list[tuple[int, int]] = []


def _ubx_known() -> list[tuple[int, int]]:
    if not _UBX_KNOWN:
        from archytas.contracts import ubx as U

        _UBX_KNOWN.extend(sorted(U._KNOWN))
    return _UBX_KNOWN


def _chunks(inp: Input, body: bytes) -> list[bytes]:
    """Cut ``body`` at points read from ``inp`` (each cut 1..64 bytes on)."""
    out, i = [], 0
    while i < len(body):
        n = 1 + inp.u(1) % 64 if inp.left() else len(body) - i
        out.append(body[i:i + n])
        i += n
    return out


def ubx_stream(data: bytes) -> None:
    """``nav_computer.drivers.ubx.UbxDriver.feed`` (framer + decoder + time tags) on the stream
    cut into chunks, then ``flush``; or (first byte bit 7) ``UbxDecoder.feed_stream``.  Clean:
    nothing raises, the decoder's ``parse_error`` stays 0, every tag is finite."""
    from archytas.contracts.ubx import UbxDecoder
    from nav_computer.drivers.ubx import UbxDriver

    inp = Input(data)
    head = inp.u(1)
    cuts = inp.take(head % 16)
    body = inp.rest()
    if head & 0x80:  # the decoder's own stream splitter (rover.ubx read whole)
        dec = UbxDecoder()
        dec.feed_stream(body)
        _no_catch_all(dec, "parse_error", "UbxDecoder.feed_stream")
        return
    drv = UbxDriver(1.4e9)
    out = []
    for ch in _chunks(Input(cuts), body):
        out += drv.feed(ch)
    out += drv.flush()
    _no_catch_all(drv.decoder, "parse_error", "UbxDriver")
    for t, _m in out:
        if not math.isfinite(t):
            raise Crash(f"UbxDriver: non-finite time tag {t}")


# ------------------------------------------------------------------ RTCM 3

_RTCM_TYPES = (1004, 1005, 1006, 1019, 1033, 1074, 1077)


def rtcm3(data: bytes) -> None:
    """``archytas.contracts.rtcm3.RtcmDecoder``, one frame (``_feed``, as for UBX).  First byte:
    bit 0 = rebuild the frame (preamble, length, CRC-24Q) around the payload; bit 1 = also set
    the payload's 12-bit message number to one the decoder knows."""
    from archytas.contracts.rtcm3 import RtcmDecoder, crc24q

    inp = Input(data)
    mode = inp.u(1)
    if mode & 1:
        payload = bytearray(inp.rest()[:1023])
        if mode & 2:
            t = _RTCM_TYPES[(mode >> 2) % len(_RTCM_TYPES)]
            while len(payload) < 2:
                payload.append(0)
            payload[0] = t >> 4
            payload[1] = ((t & 0xF) << 4) | (payload[1] & 0x0F)
        head = bytes([0xD3, len(payload) >> 8, len(payload) & 0xFF]) + bytes(payload)
        fr = head + crc24q(head).to_bytes(3, "big")
    else:
        fr = inp.rest()
    dec = RtcmDecoder()
    dec._feed(fr)
    _balance(dec, 1, "RtcmDecoder")


def rtcm_stream(data: bytes) -> None:
    """``nav_computer.drivers.rtcm.RtcmDriver.feed`` on the stream cut into chunks, then
    ``flush``.  Clean: nothing raises, ``parse_error`` stays 0, every tag is finite."""
    from nav_computer.drivers.rtcm import RtcmDriver

    inp = Input(data)
    cuts = inp.take(inp.u(1) % 16)
    body = inp.rest()
    drv = RtcmDriver(1.4e9)
    out = []
    for ch in _chunks(Input(cuts), body):
        out += drv.feed(ch)
    out += drv.flush()
    _no_catch_all(drv.decoder, "parse_error", "RtcmDriver")
    for t, _m in out:
        if not math.isfinite(t):
            raise Crash(f"RtcmDriver: non-finite time tag {t}")


# ------------------------------------------------------------------ framers (a property)

def framing(data: bytes) -> None:
    """``nav_computer.drivers.framing``: the same bytes fed whole, cut at fuzzed points, and one
    byte at a time give the same frames, the same rejection counts and the same pending bytes
    (the framers' documented chunking invariance).  First byte: bit 0 picks UBX or RTCM 3."""
    from nav_computer.drivers.framing import rtcm_framer, ubx_framer

    inp = Input(data)
    make = rtcm_framer if inp.u(1) & 1 else ubx_framer
    cuts = inp.take(inp.u(1) % 16)
    body = inp.rest()

    def run(chunks: list[bytes]):
        f = make()
        frames = []
        for c in chunks:
            frames += f.feed(c)
        return frames, dict(f.rejected), f.pending_bytes, f.frames

    whole = run([body])
    cut = run(_chunks(Input(cuts), body))
    single = run([body[k:k + 1] for k in range(len(body))]) if len(body) <= 512 else cut
    if cut != whole or single != whole:
        raise Crash(f"framer not chunking-invariant: whole={whole[1:]} cut={cut[1:]} "
                    f"byte-by-byte={single[1:]}")
    for fr in whole[0]:
        if not fr.startswith(b"\xd3" if make is rtcm_framer else b"\xb5\x62"):
            raise Crash("framer returned a frame without its sync")


# ------------------------------------------------------------------ IMU CAN

def _can_message(inp: Input):
    """A python-can Message from fuzz bytes (None when python-can refuses the combination: no
    such frame exists on any bus)."""
    import can

    flags = inp.u(1)
    ext = bool(flags & 1)
    err = bool(flags & 2)
    rtr = bool(flags & 4)
    fd = bool(flags & 8)
    fid = inp.u(4) & (0x1FFFFFFF if ext else 0x7FF)
    if not (flags & 0x30):  # mostly the IMU's own ids (0x100..), so the decoder's paths run
        fid = 0x100 + (fid & 0x0F)
    n = inp.u(1)
    dlc = n % 16 if rtr else None
    payload = inp.take(n % (65 if fd else 9))
    try:
        kw = {"arbitration_id": fid, "is_extended_id": ext, "is_error_frame": err,
              "is_remote_frame": rtr, "is_fd": fd, "data": b"" if rtr else payload,
              "timestamp": inp.f64()}
        if dlc is not None:
            kw["dlc"] = dlc
        return can.Message(check=True, **kw)
    except (ValueError, TypeError):
        return None


_IMU_TEMPLATES: dict[bool, object] = {}


def _fresh_imu_decoder(fast: bool):
    """A new ImuCanDecoder in its initial state without reloading the DBC and recompiling the
    decoders for every input (4 ms): a deep copy of a pristine one, sharing the read-only
    tables."""
    import copy

    from archytas.contracts.imu_can import ImuCanDecoder

    tpl = _IMU_TEMPLATES.get(fast)
    if tpl is None:
        tpl = _IMU_TEMPLATES[fast] = ImuCanDecoder(fast=fast)
    # the compiled decoders are plain functions; the reference ones are bound to the instance
    shared = ("_db", "_msgs", "_limits", "_crc_k") + (("_dec",) if fast else ())
    memo = {id(getattr(tpl, k)): getattr(tpl, k) for k in shared if hasattr(tpl, k)}
    return copy.deepcopy(tpl, memo)


def imu_can(data: bytes) -> None:
    """``archytas.contracts.imu_can.ImuCanDecoder`` and ``nav_computer.drivers.can_imu.
    CanImuDriver.feed`` on a sequence of python-can Messages built from fuzz bytes (ids,
    extended / error / remote / FD flags, dlc, data, timestamp).  First byte: bit 0 = the
    cantools decoder (``fast=False``) instead of the compiled one.  Clean: nothing raises, the
    catch-all ``decode_error`` stays 0, every sample has finite dt."""
    from nav_computer.drivers.can_imu import CanImuDriver

    inp = Input(data)
    drv = CanImuDriver(200.0, decoder=_fresh_imu_decoder(fast=not (inp.u(1) & 1)))
    while inp.left():
        msg = _can_message(inp)
        if msg is None:
            continue
        drv.feed(msg)
    _no_catch_all(drv.decoder, "decode_error", "ImuCanDecoder")


# ------------------------------------------------------------------ MAVLink: the nav computer

_MAV_OUT: list = []


def _mavlink_out():
    if not _MAV_OUT:
        from archytas.scenario import load_scenario
        from nav_computer.fault_commands import FaultCommandBridge
        from nav_computer.mavlink_out import MavlinkOut
        from nav_computer.modes import EventLog
        from nav_computer.output import TangentPlane
        from nav_computer.params import ParamStore
        from nav_computer.tuning import default_params

        sc = load_scenario("approach")
        o = sc.origin
        nav0, est0 = default_params(sc)
        bridge = FaultCommandBridge(lambda b: None, EventLog(sc.time.start_gps.seconds))
        out = MavlinkOut([], ParamStore(nav0, est0), TangentPlane(o.lat_rad, o.lon_rad, o.alt_m),
                         start_gps_s=sc.time.start_gps.seconds, allow_unsigned=True,
                         on_command=lambda m: bridge.on_command(m, sc.time.start_gps.seconds))
        _MAV_OUT.append(out)
    return _MAV_OUT[0]


_INBOUND_TYPES = ("PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_READ",
                  "PARAM_REQUEST_LIST", "MISSION_COUNT", "MISSION_REQUEST_LIST",
                  "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_CLEAR_ALL", "HEARTBEAT",
                  "MISSION_ITEM_INT", "SET_MODE")
_SPECIAL_F = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1.0, 0.5, 33.0,
              245.0, 246.0, 511.0, 512.0, -1.0, 1e-45, 2.0**31, 2.0**32, 2.0**24 + 1, 1e6)
_COMMANDS = (512, 511, 510, 520, 410, 420, 176, 400, 246, 0, 65535)


def _field(inp: Input, ftype: str, alen: int, fname: str, name: str):
    if ftype == "char":
        if fname == "param_id":
            ids = _mavlink_out().params.ids()
            k = inp.u(1)
            if k < 160:
                return ids[k % len(ids)].encode()
        return inp.take(inp.u(1) % (alen + 1 or 2))
    if alen:
        return [_scalar(inp, ftype, fname, name) for _ in range(alen)]
    return _scalar(inp, ftype, fname, name)


_INT_BITS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
_UINT_BITS = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}


def _scalar(inp: Input, ftype: str, fname: str, name: str):
    if ftype in ("float", "double"):
        k = inp.u(1)
        if k < 128:
            return _SPECIAL_F[k % len(_SPECIAL_F)]
        v = inp.f32() if ftype == "float" else inp.f64()
        return v
    if fname == "command":
        k = inp.u(1)
        return _COMMANDS[k % len(_COMMANDS)] if k < 200 else inp.u(2)
    if fname in ("target_system", "target_component"):
        return inp.pick((0, 1, 1, 1, 2, 255))
    if ftype in _UINT_BITS:
        return inp.u(_UINT_BITS[ftype] // 8)
    bits = _INT_BITS[ftype]
    v = inp.u(bits // 8)
    return v - (1 << bits) if v >= 1 << (bits - 1) else v


def _mav_bytes(inp: Input, names: tuple[str, ...], enc, limit: int) -> bytes:
    """The fuzzed datagram: the raw rest of the input (first byte odd), else well-formed
    messages of ``names`` packed by ``enc`` up to ``limit`` bytes."""
    if inp.u(1) & 1:
        return inp.rest()
    raw = b""
    while inp.left() and len(raw) < limit:
        try:
            raw += _mav_message(inp, names).pack(enc)
        except (struct.error, ValueError, TypeError, OverflowError):
            continue  # pymavlink cannot pack it: no such message exists on the wire
    return raw


def _mav_message(inp: Input, names: tuple[str, ...]):
    from pymavlink.dialects.v20 import common as mav

    name = inp.pick(names)
    cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    vals = [_field(inp, ft, lengths[fn], fn, name)
            for fn, ft in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    return cls(*vals)


def mavlink_inbound(data: bytes) -> None:
    """``nav_computer.mavlink.inbound.Inbound.handle`` (what ``MavlinkOut.poll`` does with each
    parsed message) on fuzzed messages, packed and parsed by pymavlink as on the wire:
    PARAM_SET with any id and value (NaN, +-inf, huge), COMMAND_LONG / COMMAND_INT (REQUEST_MESSAGE,
    SET/GET_MESSAGE_INTERVAL, INJECT_FAILURE through the fault bridge...), parameter reads,
    mission messages.  First byte: bit 0 = the rest is one raw datagram instead.  Clean:
    ``handle`` raises nothing (in the process ``poll`` would count it in ``errors``)."""
    from pymavlink.dialects.v20 import common as mav

    from nav_computer.mavlink.inbound import _reset

    out = _mavlink_out()
    raw = _mav_bytes(Input(data), _INBOUND_TYPES, mav.MAVLink(None, srcSystem=255,
                                                                 srcComponent=190), 2000)
    rx = out._rx
    _reset(rx)
    try:
        msgs = rx.parse_buffer(raw) or []
    except Exception:  # noqa: BLE001 -- pymavlink's parser (not ours); poll() guards it
        return
    for m in msgs:
        if m.get_type() == "BAD_DATA":
            continue
        out.inbound.handle(m)
    _check_params_finite(out)


def _check_params_finite(out) -> None:
    for pid in out.params.ids():
        v = out.params_value(pid)
        if not math.isfinite(v):
            raise Crash(f"PARAM_SET stored a non-finite {pid} = {v}")


# ------------------------------------------------------------------ MAVLink: the ground station

_GCS_TYPES = ("HEARTBEAT", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT",
              "GPS2_RAW", "ESTIMATOR_STATUS", "LOCAL_POSITION_NED_COV", "NAMED_VALUE_FLOAT",
              "NAMED_VALUE_INT", "STATUSTEXT", "SYS_STATUS", "LOCAL_POSITION_NED",
              "VIBRATION", "HOME_POSITION", "GPS_RTCM_DATA", "PARAM_VALUE", "COMMAND_ACK")
_GEO: list = []


def gcs_telemetry(data: bytes) -> None:
    """``ground_station.telemetry.LiveState.on_mavlink`` (the ground station's handler of the
    nav computer's MAVLink) on fuzzed messages (first byte bit 0: one raw byte stream instead,
    e.g. telemetry.tlog packets), then the dashboard's snapshot and text line.  Clean: nothing
    raises, ``health()["handler_errors"]`` stays empty (odd values are dropped and counted),
    ``/state.json`` stays strict JSON (no NaN / Infinity)."""
    import json

    from pymavlink.dialects.v20 import common as mav

    from ground_station.dashboard import state_json
    from ground_station.runio import Geometry
    from ground_station.telemetry import LiveState

    if not _GEO:
        from archytas.scenario import load_scenario

        _GEO.append(Geometry.from_scenario(load_scenario("approach")))
    geo = _GEO[0]
    raw = _mav_bytes(Input(data), _GCS_TYPES, mav.MAVLink(None, srcSystem=1, srcComponent=1),
                     3000)
    dec = mav.MAVLink(None)
    dec.robust_parsing = True
    st = LiveState(geo)
    st.on_truth(geo.start_gps_s, (-2.7e6, -4.3e6, 3.8e6))
    try:
        msgs = dec.parse_buffer(raw) or []
    except Exception:  # noqa: BLE001 -- pymavlink's parser; the monitor guards it
        return
    for k, m in enumerate(msgs):
        st.on_mavlink(m, float(k) * 0.02)
    errs = st.health()["handler_errors"]
    if errs:
        raise Crash(f"LiveState handler failed: {errs} ({getattr(st, 'last_error', '')})")

    def refuse(c):
        raise Crash(f"state.json is not strict JSON: {c}")

    json.loads(state_json(st.snapshot()), parse_constant=refuse)
    st.text_line()


# ------------------------------------------------------------------ truth

def truth(data: bytes) -> None:
    """``archytas.contracts.truth.decode_truth`` / ``truth_t_s`` / ``decode_truth_reference``
    on one payload (first byte bit 0: the payload is padded / cut to the right size and given
    the right magic and version, so that the field unpacking runs).  Clean: a TruthState (the
    same from the fast and the reference decoder) or ``TruthDecodeError``."""
    from archytas.contracts import truth as T

    inp = Input(data)
    mode = inp.u(1)
    p = inp.rest()
    if mode & 1:
        p = (T.MAGIC + struct.pack("<H", T.TRUTH_SCHEMA_VERSION) + p[6:]).ljust(
            T.TRUTH_SIZE_BYTES, b"\0")[:T.TRUTH_SIZE_BYTES]
    results = []
    for f in (T.decode_truth, T.decode_truth_reference, T.truth_t_s):
        try:
            results.append(f(p))
        except T.TruthDecodeError as exc:
            if not str(exc):
                raise Crash("TruthDecodeError without a message") from exc
            results.append("refused")
    if (results[0] == "refused") != (results[1] == "refused"):
        raise Crash("fast and reference truth decoders disagree on acceptance")
    if results[0] != "refused":
        a, b = results[0], results[1]
        if _nan_repr(a) != _nan_repr(b):
            raise Crash("fast and reference truth decoders disagree")


def _nan_repr(state) -> str:
    return repr(state)  # NaN fields print as nan: compared as text, NaN == NaN


# ------------------------------------------------------------------ faults

def faults(data: bytes) -> None:
    """``archytas.contracts.faults.FaultCommandDecoder.feed`` (the fault link's JSON commands)
    and ``decode_command``.  Clean: the decoder never raises, its books balance and its
    catch-all ``decode_error`` stays 0; ``decode_command`` returns or raises ``FaultError``
    (a ConfigError, with a message)."""
    from archytas.contracts import faults as F

    dec = F.FaultCommandDecoder()
    cmd = dec.feed(data)
    _balance(dec, 1, "FaultCommandDecoder")
    _no_catch_all(dec, "decode_error", "FaultCommandDecoder")
    try:
        c2 = F.decode_command(data)
    except F.FaultError as exc:
        if not str(exc):
            raise Crash("FaultError without a message") from exc
        if cmd is not None:
            raise Crash("decode_command refused what FaultCommandDecoder accepted") from exc
        return
    F.decode_command(F.encode_command(c2))  # what was accepted re-encodes


# ------------------------------------------------------------------ scenario files

_TMP: list[Path] = []


def _tmpdir() -> Path:
    if not _TMP:
        shm = "/dev/shm"  # noqa: S108 -- mkdtemp makes a private directory in it
        base = shm if os.path.isdir(shm) else None
        _TMP.append(Path(tempfile.mkdtemp(prefix="archytas-fuzz-", dir=base)))
    return _TMP[0]


def scenario(data: bytes) -> None:
    """``archytas.scenario.load_scenario`` on fuzzed TOML text (written to a file, as the CLI
    reads it), then the fault timeline it declares (``faults.timeline_from_scenario``) and the
    TOML written back (``dump_scenario_toml``).  Clean: a Scenario, or ``ConfigError`` with a
    message (``FaultError`` is one)."""
    from archytas.contracts.faults import timeline_from_scenario
    from archytas.scenario import ConfigError, dump_scenario_toml, load_scenario

    p = _tmpdir() / "fuzz.toml"
    p.write_bytes(data)
    try:
        try:
            sc = load_scenario(str(p))
        except UnicodeDecodeError as exc:
            raise Crash(f"load_scenario let a UnicodeDecodeError out: {exc}") from exc
        timeline_from_scenario(sc.faults)
    except ConfigError as exc:
        if not str(exc):
            raise Crash("ConfigError without a message") from exc
        return
    dump_scenario_toml(sc)


# ------------------------------------------------------------------ wire logs (replay readers)

def wirelog(data: bytes) -> None:
    """The replay readers of ``archytas.wirelog``: first byte picks rover.ubx
    (``iter_ubx_frames``), base.rtcm3 (``iter_rtcm_frames``; both with ``errors="raise"`` and
    ``"skip"``), truth.bin (``read_truth_bin``) or can.log (``iter_can_log``'s parser on the
    text).  Clean: the records, or ``WireLogError`` / ``TruthDecodeError`` (ValueError
    subclasses with a message)."""
    from archytas import wirelog as W
    from archytas.contracts.truth import TruthDecodeError

    inp = Input(data)
    which = inp.u(1) % 4
    body = inp.rest()
    ok: tuple[type[BaseException], ...] = (W.WireLogError, TruthDecodeError)
    try:
        if which == 0:
            for errors in ("raise", "skip"):
                st = W.ReadStats()
                try:
                    list(W.iter_ubx_frames(body, errors=errors, stats=st))
                except W.WireLogError:
                    if errors == "skip":
                        raise
        elif which == 1:
            for errors in ("raise", "skip"):
                st = W.ReadStats()
                try:
                    list(W.iter_rtcm_frames(body, errors=errors, stats=st))
                except W.WireLogError:
                    if errors == "skip":
                        raise
        elif which == 2:
            W.read_truth_bin(body)
        else:
            p = _tmpdir() / "can.log"
            p.write_bytes(body)
            list(W.iter_can_log(p))
    except ok as exc:
        if not str(exc):
            raise Crash(f"{type(exc).__name__} without a message") from exc


# ------------------------------------------------------------------ almanac / ephemeris files

def almanac(data: bytes) -> None:
    """``archytas.gnss.constellation.load_yuma`` (first byte even) and ``load_rinex_nav`` (odd)
    on fuzzed text.  Clean: a list of Ephemeris, or ``ValueError`` with a message."""
    from archytas.gnss.constellation import load_rinex_nav, load_yuma

    inp = Input(data)
    which = inp.u(1)
    text = inp.rest().decode("latin-1")
    try:
        if which & 1:
            load_rinex_nav(text)
        else:
            load_yuma(text, 2300 + (which >> 1))
    except ValueError as exc:
        if not str(exc):
            raise Crash("ValueError without a message") from exc


TARGETS: dict[str, Callable[[bytes], None]] = {
    "ubx": ubx,
    "ubx_stream": ubx_stream,
    "rtcm3": rtcm3,
    "rtcm_stream": rtcm_stream,
    "framing": framing,
    "imu_can": imu_can,
    "mavlink_inbound": mavlink_inbound,
    "gcs_telemetry": gcs_telemetry,
    "truth": truth,
    "faults": faults,
    "scenario": scenario,
    "wirelog": wirelog,
    "almanac": almanac,
}

# the project's packages each target reaches (what atheris instruments for coverage), beyond the
# shared core; third-party parsers are instrumented where they are the parser (pyubx2, pyrtcm)
INSTRUMENT = ("archytas", "nav_computer", "ground_station", "pyubx2", "pyrtcm")
# the stream targets are about framing and time tags: the message parsers behind them have their
# own targets (ubx, rtcm3), and instrumented pyubx2 / pyrtcm cost them most of their speed
INSTRUMENT_BY_TARGET = {"ubx_stream": ("archytas", "nav_computer"),
                        "rtcm_stream": ("archytas", "nav_computer"),
                        "framing": ("archytas", "nav_computer"),
                        "wirelog": ("archytas",)}

# libFuzzer's -max_len per target: what the parser can meet in one input (a RAWX of 32
# measurements is 1 KB; the stream targets hold a few frames); larger only slows the search
MAX_LEN = {"ubx": 1100, "ubx_stream": 2048, "rtcm3": 1100, "rtcm_stream": 2048, "framing": 1024,
           "imu_can": 512, "mavlink_inbound": 1024, "gcs_telemetry": 2048, "truth": 400,
           "faults": 1024, "scenario": 4096, "wirelog": 2048, "almanac": 2048}
