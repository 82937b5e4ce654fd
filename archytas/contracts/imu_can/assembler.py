"""``ImuCanDecoder``: frames -> samples.  Seven frames of one counter make a sample; CRC, counter,
time and range checks reject by reason and never raise (the consumer's side of the contract)."""

from __future__ import annotations

import collections
import functools
from collections import Counter
from typing import Any, cast

import can
from cantools.database.can import Database

from archytas.contracts.imu_can.codec import DECODE_FIELDS, _compile_decoder, _crc_after_id
from archytas.contracts.imu_can.contract import (
    _J1850_PAIR,
    _J1850_TABLE,
    COUNTER_MODULUS,
    FRAME_IDS,
    FRAMES_PER_SAMPLE,
    GRADE_NAMES,
    ID_ACCEL_RATE_Z,
    ID_ACCEL_XY,
    ID_HEADING,
    ID_INCL,
    ID_RATE_XY,
    ID_STATUS,
    ID_TIME,
    TIME_JUMP_CONFIRM_S,
    TIME_LSB_S,
    US_PER_WEEK,
    ImuWireSample,
    load_db,
)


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
                if fid == ID_TIME and _time_s(values) > _time_s(group[ID_TIME]):
                    # the 4-bit counter came round: a sample 16 k later (the group's other frames
                    # were lost, e.g. the link went down), never a copy; it starts its own group
                    self.rejected["incomplete"] += len(group)
                    self._group = {fid: values}
                    return None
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

    def drop_partial(self) -> int:
        """Drop the sample being assembled and a candidate held aside (the wire was declared
        lost: ``NavComputer`` on "IMU lost").  Their other frames would have come long before;
        a later frame with the same 4-bit counter is one of a sample 16 k later, after an outage
        (the link down from inside one sample to inside another), and joined to them made a
        sample with the old sample's time and the new one's data.  Counted like a group a newer
        sample ends (``incomplete``) or by the candidate's reasons; returns the frames dropped."""
        n = len(self._group) + len(self._shadow)
        if self._group:
            self.rejected["incomplete"] += len(self._group)
            self._group, self._group_counter = {}, None
        if self._shadow:
            self._flush_shadow()
        return n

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


def _time_s(time_values: tuple) -> float:
    """GPS s of a decoded IMU_TIME frame's (week, time of week), as ``_complete_group``."""
    week, tow = time_values
    return (int(week) * US_PER_WEEK + round(tow / TIME_LSB_S)) / 1_000_000
