"""Fuzz targets and hypothesis strategies shared by tests/fuzz (unit run, a few hundred examples)
and bench/bench_fuzz.py (>= 1e5 cases per decoder).  Each target feeds one case to a decoder and
checks its contract: it never raises, and whatever it does not accept it counts.

Decoders: fault commands (contracts.faults), scenario files (archytas.scenario.parse_scenario on
mutated dicts and TOML text: only ConfigError may come out), MAVLink commands (pymavlink parser
through mavlink_security.CommandAuthenticator), IMU CAN frames (contracts.imu_can), UBX
(contracts.ubx), RTCM 3 (contracts.rtcm3)."""

from __future__ import annotations

import copy
import tomllib
from collections import Counter

from hypothesis import strategies as st

from archytas.contracts import faults as F
from archytas.scenario import SCENARIO_DIR, ConfigError, parse_scenario

# ------------------------------------------------------------------ generic mutation of bytes

def mutate_bytes(data: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    """ops: (kind, position, value): 0 flip a bit, 1 set a byte, 2 delete, 3 insert, 4 truncate."""
    buf = bytearray(data)
    for kind, pos, val in ops:
        if not buf and kind != 3:
            continue
        i = pos % (len(buf) + (1 if kind == 3 else 0)) if (buf or kind == 3) else 0
        if kind == 0:
            buf[i] ^= 1 << (val % 8)
        elif kind == 1:
            buf[i] = val % 256
        elif kind == 2:
            del buf[i]
        elif kind == 3:
            buf.insert(i, val % 256)
        else:
            del buf[i:]
    return bytes(buf)


OPS = st.lists(st.tuples(st.integers(0, 4), st.integers(0, 1 << 16), st.integers(0, 255)),
               max_size=6)


def mutated(corpus: list[bytes]):
    """Either random bytes or a corpus frame with a few mutations (or two frames glued)."""
    return st.one_of(
        st.binary(max_size=300),
        st.builds(mutate_bytes, st.sampled_from(corpus), OPS),
        st.builds(
            lambda a, b, ops: mutate_bytes(a + b, ops),
            st.sampled_from(corpus),
            st.sampled_from(corpus),
            OPS,
        ),
    )


# ------------------------------------------------------------------ fault commands

def fault_corpus() -> list[bytes]:
    out = []
    for kind, spec in F.CATALOGUE.items():
        # a required value in range: a PRN, the first choice, else 1 (a latitude, a count)
        params = {p.name: (7 if p.name == "prn" else (p.choices[0] if p.choices else 1))
                  for p in spec.params if p.required}
        out.append(
            F.encode_command(
                F.inject(F.validate_fault(spec.targets[0], kind, 1.0, 2.0, params, fault_id=kind))
            )
        )
    out += [
        F.encode_command(F.clear("x")),
        F.encode_command(F.clear(target="imu_can", kind="spikes")),
        F.encode_command(F.clear()),
    ]
    return out


JSON_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False),
    st.text(max_size=20),
)
JSON = st.recursive(
    JSON_LEAF,
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=4),
    max_leaves=20,
)


def fault_command_cases():
    import json

    corpus = fault_corpus()

    def field_swap(raw: bytes, path_key: str, value) -> bytes:
        d = json.loads(raw)
        tgt = d.get("fault", d)
        if path_key.startswith("params.") and isinstance(tgt.get("params"), dict):
            tgt["params"][path_key[7:]] = value
        else:
            tgt[path_key] = value
        return json.dumps(d).encode()

    keys_ = st.sampled_from(["v", "action", "id", "target", "type", "start_s",
                             "duration_s", "params",
                             "params.prn", "params.probability", "params.axis", "source", "extra"])
    return st.one_of(mutated(corpus), st.builds(field_swap, st.sampled_from(corpus), keys_, JSON),
                     JSON.map(lambda o: json.dumps(o).encode()))


class FaultCommandTarget:
    def __init__(self):
        self.dec = F.FaultCommandDecoder()
        self.cases = 0

    def __call__(self, payload: bytes) -> None:
        self.cases += 1
        cmd = self.dec.feed(payload)
        if cmd is not None:  # accepted: it must re-encode and decode to the same command
            assert F.decode_command(F.encode_command(cmd)).action == cmd.action
        assert self.dec.accepted + sum(self.dec.rejected.values()) == self.cases
        # every error is a FaultError
        assert self.dec.rejected["decode_error"] == 0, self.dec.last_error

    @property
    def accepted(self) -> int:
        return self.dec.accepted

    def rejects(self) -> Counter:
        return self.dec.rejected


# ------------------------------------------------------------------ scenario files

def scenario_raws() -> list[dict]:
    return [tomllib.loads(p.read_text()) for p in sorted(SCENARIO_DIR.glob("*.toml"))]


def _set_path(d: dict, path: list, value):
    cur = d
    for k in path[:-1]:
        if isinstance(cur, dict) and k in cur:
            cur = cur[k]
        elif isinstance(cur, list) and isinstance(k, int) and cur:
            cur = cur[k % len(cur)]
        else:
            return d
    last = path[-1]
    if isinstance(cur, dict):
        if value is _DELETE:
            cur.pop(last, None)
        else:
            cur[last] = value
    elif isinstance(cur, list) and cur and isinstance(last, int):
        cur[last % len(cur)] = None if value is _DELETE else value
    return d


_DELETE = object()


def _paths(o, prefix=()):
    if isinstance(o, dict):
        for k, v in o.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


TOML_VALUE = st.one_of(
    JSON_LEAF,
    st.lists(JSON_LEAF, max_size=4),
    st.dictionaries(st.text(max_size=8), JSON_LEAF, max_size=3),
    st.just(_DELETE),
    st.floats(),
    st.just(float("inf")),
)


def scenario_dict_cases():
    raws = scenario_raws()
    all_paths = sorted({p for r in raws for p in _paths(r)}, key=str)
    extra = [("faults",), ("faults", 0), ("faults", 0, "params"), ("flight_plan",
                                                                   "runway"), ("bogus",)]

    def build(i, muts):
        d = copy.deepcopy(raws[i % len(raws)])
        for path, value in muts:
            _set_path(d, list(path), copy.deepcopy(value))
        return d

    return st.builds(
        build,
        st.integers(0, 10),
        st.lists(st.tuples(st.sampled_from(all_paths + extra), TOML_VALUE), min_size=1, max_size=4),
    )


def scenario_text_cases():
    texts = [p.read_bytes() for p in sorted(SCENARIO_DIR.glob("*.toml"))]
    return st.builds(mutate_bytes, st.sampled_from(texts), OPS)


def _section(msg: str) -> str:
    """The scenario section a ConfigError names ("flight_plan.runway must be ..." ->
    flight_plan; "fuzz.toml: unknown key(s) ..." -> top_level)."""
    import re

    if msg.startswith("fuzz.toml:"):
        return "top_level"
    m = re.match(r"[A-Za-z_]+", msg)
    return m.group(0) if m else "other"


class ScenarioTarget:
    """Only ConfigError may leave parse_scenario; the timeline reader refuses with FaultError."""

    def __init__(self):
        self.cases = 0
        self.rejected: Counter[str] = Counter()
        self.accepted = 0

    def feed_dict(self, raw) -> None:
        self.cases += 1
        try:
            sc = parse_scenario(raw, "fuzz.toml")
            F.timeline_from_scenario(sc.faults)
        except ConfigError as exc:
            assert str(exc)
            self.rejected[f"{type(exc).__name__}:{_section(str(exc))}"] += 1
            return
        self.accepted += 1

    def feed_text(self, data: bytes) -> None:
        try:
            raw = tomllib.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError):
            self.cases += 1
            self.rejected["not_toml"] += 1
            return
        self.feed_dict(raw)

    def rejects(self) -> Counter:
        return self.rejected


# ------------------------------------------------------------------ MAVLink commands

def mavlink_corpus() -> list[bytes]:
    from pymavlink.dialects.v20 import common as mav

    from archytas.mavlink_security import passphrase_to_key, signing_timestamp

    s = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    out = [s.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(s),
           s.param_set_encode(1, 1, b"EKF_GATE", 3.0, 9).pack(s),
           s.command_int_encode(1, 1, 0, 420, 0, 0, 1, 2, 0, 0, 0, 0, 0).pack(s),
           s.heartbeat_encode(6, 8, 0, 0, 0).pack(s)]
    s.signing.secret_key, s.signing.sign_outgoing = passphrase_to_key("fuzz"), True
    s.signing.timestamp = signing_timestamp()
    out += [s.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(s),
            s.param_set_encode(1, 1, b"EKF_GATE", 3.0, 9).pack(s)]
    return out


class MavlinkTarget:
    """Each case (one datagram's bytes, parsed by one long-lived parser: a frame cut off at the
    end of a case is completed by the next, as on the nav computer's link) is ``accepted`` if it
    yielded a command with a valid signature, else rejected under the first reason that applies:
    a signing refusal (``unsigned:<MSG>`` / ``bad_signature:<MSG>``), ``bad_data`` (pymavlink's
    BAD_DATA: CRC, length, prefix), ``not_a_command`` (only other messages), ``incomplete``
    (nothing complete yet: bytes held by the parser, or dropped while it resynchronises).
    The authenticator's own message-level books must balance too."""

    def __init__(self):
        from archytas.mavlink_security import CommandAuthenticator, passphrase_to_key

        self.auth = CommandAuthenticator(passphrase_to_key("fuzz"))
        self.cases = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def __call__(self, data: bytes) -> None:
        a = self.auth
        self.cases += 1
        ref0, pe0, nc0 = Counter(a.refused), a.parse_errors, a.not_commands
        out = a.feed(data)
        for m in out:
            assert m.get_type() in ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET") and m.get_signed()
        if out:
            self.accepted += 1
        else:
            new = Counter(a.refused)
            new.subtract(ref0)
            refused = sorted(k for k, v in new.items() if v > 0)
            if refused:
                self.rejected[refused[0]] += 1
            elif a.parse_errors > pe0:
                self.rejected["bad_data"] += 1
            elif a.not_commands > nc0:
                self.rejected["not_a_command"] += 1
            else:
                self.rejected["incomplete"] += 1
        assert self.accepted + sum(self.rejected.values()) == self.cases
        assert a.messages == (a.parse_errors + a.refusals() + sum(a.accepted.values())
                              + a.not_commands), a.stats()
        assert a.internal_errors == 0, a.last_error

    def rejects(self) -> Counter:
        return self.rejected


# ------------------------------------------------------------------ wire decoders (others' codecs)

class FrameDecoderTarget:
    """``feed(bytes)`` decoders (UbxDecoder, RtcmDecoder): never raise; accepted + rejected =
    fed."""

    def __init__(self, decoder_cls):
        self.dec = decoder_cls()
        self.cases = 0

    def __call__(self, data: bytes) -> None:
        self.cases += 1
        self.dec.feed(data)
        assert self.dec.accepted + sum(self.dec.rejected.values()) == self.cases, (
            self.dec.rejected, self.cases)
        assert self.dec.rejected["parse_error"] == 0, data.hex()  # the catch-all: a hidden crash

    @property
    def accepted(self) -> int:
        return self.dec.accepted

    def rejects(self) -> Counter:
        return Counter(self.dec.rejected)


def ubx_corpus() -> list[bytes]:
    from pyubx2 import UBXMessage

    return [UBXMessage("NAV", "NAV-CLOCK", 0, iTOW=1000, clkB=5, clkD=3, tAcc=10,
                       fAcc=20).serialize(),
            UBXMessage("NAV", "NAV-PVT", 0, iTOW=2000, lat=36.6, lon=-121.8, height=10000,
                       numSV=9).serialize(),
            UBXMessage("RXM", "RXM-RAWX", 0, rcvTow=3.0, week=2300, numMeas=1, prMes_01=2.1e7,
                       cpMes_01=1.1e8,
                       doMes_01=100.0, gnssId_01=0, svId_01=5, cno_01=40).serialize()]


def rtcm_corpus() -> list[bytes]:
    from archytas.contracts.rtcm3 import StationPosition, encode_1005

    return [encode_1005(StationPosition(station_id=1, arp_ecef_m=(-2.7e6, -4.3e6, 3.8e6)))]


CAN_FRAME = st.tuples(
    st.integers(0, 0x7FF),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
    st.booleans(),
    st.integers(0, 15),
)


def imu_can_cases():
    """(arbitration_id, data, extended, remote, dlc) or a mutated valid frame."""
    from archytas.contracts.imu_can import ImuWireSample, encode_sample

    frames = []
    for k in range(3):
        s = ImuWireSample(1.4e9 + k / 200, (0.1, 0.2, -9.8), (0.01, 0.02, 0.03), 0.0, 0.0, 1.0)
        frames += [(m.arbitration_id, bytes(m.data), False, False, 8) for m in encode_sample(s, k)]

    def mut(f, ops, flip_id):
        fid, data, ext, rtr, dlc = f
        return (fid ^ flip_id, mutate_bytes(data, ops), ext, rtr, dlc)

    return st.one_of(
        CAN_FRAME,
        st.builds(mut, st.sampled_from(frames), OPS, st.sampled_from([0, 0, 0, 1, 0x100])),
        st.sampled_from(frames),
    )


class ImuCanTarget:
    """Frames: ``frames_fed == accepted + pending + rejected`` (counter jumps are events, not
    frames).  A tuple python-can refuses to build is not a frame (``not_frames``, not fed)."""

    def __init__(self, decoder_cls):
        self.dec = decoder_cls()
        self.cases = 0
        self.not_frames = 0

    def __call__(self, case) -> None:
        import can

        fid, data, ext, rtr, dlc = case
        self.cases += 1
        try:
            msg = can.Message(
                arbitration_id=fid,
                data=data,
                is_extended_id=ext,
                is_remote_frame=rtr,
                dlc=dlc if rtr else len(data),
            )
        except ValueError:  # python-can refuses the combination: not a frame on any bus
            self.cases -= 1
            self.not_frames += 1
            return
        self.dec.feed(msg)
        d = self.dec
        assert d.frames_fed == self.cases
        assert d.frames_fed == (d.accepted + d.pending + sum(d.rejected.values())
                                - d.rejected["counter_jump"])
        assert d.rejected["decode_error"] == 0, case  # the catch-all: a hidden crash

    @property
    def accepted(self) -> int:
        return self.dec.accepted

    @property
    def pending(self) -> int:
        return self.dec.pending

    def rejects(self) -> Counter:
        c = Counter(self.dec.rejected)
        c.pop("counter_jump", None)  # an event count, not frames (the sample itself is accepted)
        return c
