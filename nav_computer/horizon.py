"""Fusion time horizon (PX4 EKF2's approach): measurements wait in bounded ring buffers and are
fused in measurement-time order at a fixed delay behind the newest IMU sample, the IMU leading;
the output is predicted forward from the horizon to the newest IMU sample.

Ordering rule (what makes the live node and ``nav_computer.replay`` give identical output):

1. Every item carries a *measurement* time ``t_s`` (GPS seconds) set by its driver: IMU = the
   sample time; rover RXM-RAWX = its receiver time of week; base observations = their epoch time
   (plus the configured datalink latency); a message without a time of its own (1005, 1019, ...)
   takes the time of the previous timed message of the same wire, so it keeps its stream place.
2. Items are ordered by the key ``(t_us, wire rank, stream sequence)``: ``t_us`` is ``t_s`` rounded
   to whole microseconds (so float noise never reorders), ranks are imu 0 < base 1 < rover 2 (the
   IMU sample at t brings the state *to* t, then the base data of t, then the rover epoch of t),
   and the sequence number is the order of arrival on that one wire (a single ordered stream in
   both live and replay).
3. The horizon is ``H = newest IMU time - delay_s``.  Items are released (popped) only when an IMU
   sample is pushed (and at the end, ``drain``), and only those with ``t <= H``.  Arrival order
   across wires therefore never matters as long as an item arrives within ``delay_s`` of sim time.
4. An item whose key is below the key of something already released is *late*: it is counted
   (``late`` by wire) and dropped, never fused out of order.  Replay feeds every wire in
   measurement order, so it has no late items; a live run equals its replay iff its ``late`` count
   is zero (the node reports it).
5. At the end (``drain``) everything with ``t <= newest IMU time`` is released; later items never
are.
6. In lockstep (fast) mode the live node also knows how far each GNSS source has *published*:
   its lockstep acks (``archytas/clock/ack/<node>``), which Zenoh delivers after the frames that
   node published before them.  So every GNSS item comes with ``sent_after_s``, its source's
   last ack before it: the item left its source at that bench time or later.  Lateness is judged
   on that bench time, not on how far this process has got with the IMU: an item is late iff
   ``t < sent_after_s - delay_s`` (the realtime rule, with the publisher's clock for the newest
   IMU sample).  ``through_s`` (the oldest of the sources' last acks, set by the node) caps the
   release strictly below ``through_s - delay_s``, so nothing that can still arrive on time has
   been passed.  Which items are late, and where each is released, then follow from sim times
   alone: the live run is the same whatever the machine's load, and equals its replay when
   nothing is late.  Replay and realtime leave ``through_s`` None (no cap).
7. Handing out is lazy (``iter_ready``): ``peek`` during the release of an item gives the item
   that follows it, however the release is cut into batches (a look-ahead such as the next IMU
   sample of a split step is the same live and in replay).

Buffers are bounded (PX4's ring buffers): when one is full its oldest item is dropped and counted
(``overflow``); with the horizon advancing at every IMU sample that only happens if a wire runs
more than the buffer's span ahead of the IMU.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from nav_computer.ins.quaternion import quat_from_rotvec, quat_mul, quat_normalise, quat_to_dcm
from nav_computer.ins.seed_ins import dcm_body_to_enu as _seed_dcm_body_to_enu
from nav_computer.types import ImuSample, NavSolution

WIRES: tuple[str, ...] = ("imu", "base", "rover")
RANK: dict[str, int] = {w: i for i, w in enumerate(WIRES)}
DEFAULT_DELAY_S = 0.2  # > the lockstep window (0.1 s, contracts.clock) plus transport jitter


def time_key_us(t_s: float) -> int:
    """Measurement time in whole microseconds (the ordering key)."""
    return int(round(t_s * 1e6))


class Timed(NamedTuple):
    """One buffered measurement; ordered by (t_us, rank, seq) -- the rule of this module.
    (An immutable named tuple: ordering is the tuple's, the key fields first and unique per
    item, so the payload is never compared; ~5x cheaper to make than a frozen dataclass.)"""

    t_us: int
    rank: int
    seq: int
    t_s: float
    wire: str
    payload: Any

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.t_us, self.rank, self.seq)


class FusionHorizon:
    """Bounded per-wire buffers released in measurement-time order at ``newest IMU - delay_s``."""

    def __init__(self, delay_s: float = DEFAULT_DELAY_S, capacity: dict[str, int] | None = None):
        if delay_s < 0:
            raise ValueError("delay_s must be >= 0")
        self.delay_s = float(delay_s)
        self.through_s: float | None = None  # rule 6: GNSS sources known complete up to here
        self.late_examples: list[dict] = []
        cap = {"imu": 2000, "base": 4096, "rover": 512}
        cap.update(capacity or {})
        self.capacity = cap
        self._buf: dict[str, list[Timed]] = {w: [] for w in WIRES}
        self._seq: dict[str, int] = {w: 0 for w in WIRES}
        self._last_key: tuple[int, int, int] | None = None
        self.newest_imu_s: float | None = None
        self.late: Counter[str] = Counter()
        self.overflow: Counter[str] = Counter()
        self.pushed: Counter[str] = Counter()
        self.released: Counter[str] = Counter()

    # ------------------------------------------------------------------ input
    def push(self, wire: str, t_s: float, payload: Any, sent_after_s: float | None = None) -> bool:
        """Buffer one item; False when it is late (and dropped).  Pushing an IMU sample moves the
        horizon; call ``pop_ready`` after it.  ``sent_after_s``: lockstep, the bench time its
        source had acked before sending it (rule 6)."""
        if wire not in RANK:
            raise ValueError(f"unknown wire {wire!r}; wires: {', '.join(WIRES)}")
        if not math.isfinite(t_s):
            self.late[wire] += 1
            return False
        seq = self._seq[wire]
        self._seq[wire] = seq + 1
        item = Timed(time_key_us(t_s), RANK[wire], seq, float(t_s), wire, payload)
        if (self._last_key is not None and item.key < self._last_key) or (
                sent_after_s is not None and item.t_us < self.late_before_us(sent_after_s)):
            self.late[wire] += 1
            if len(self.late_examples) < 8:  # for the report: which item, behind what
                self.late_examples.append(
                    {
                        "wire": wire,
                        "t_s": float(t_s),
                        "type": type(payload).__name__,
                        "behind_t_us": None if self._last_key is None else self._last_key[0],
                        "behind_rank": None if self._last_key is None else self._last_key[1],
                        "through_s": self.through_s,
                        "sent_after_s": sent_after_s,
                    }
                )
            return False
        buf = self._buf[wire]
        if buf and item.key < buf[-1].key:
            bisect.insort(buf, item)
        else:
            buf.append(item)
        if len(buf) > self.capacity[wire]:
            buf.pop(0)
            self.overflow[wire] += 1
        self.pushed[wire] += 1
        if wire == "imu" and (self.newest_imu_s is None or t_s > self.newest_imu_s):
            self.newest_imu_s = float(t_s)
        return True

    # ------------------------------------------------------------------ output
    @property
    def horizon_s(self) -> float | None:
        if self.newest_imu_s is None:
            return None
        return self.newest_imu_s - self.delay_s

    def pop_ready(self, drain: bool = False) -> list[Timed]:
        """Release, in key order, every item with ``t <= H`` (``t <= newest IMU`` when draining);
        ``H`` is capped by ``through_s`` when the node sets it (rule 6).  All at once: for a
        caller that does not look ahead (``peek``) while it handles them; the node iterates
        ``iter_ready``."""
        return list(self.iter_ready(drain))

    def iter_ready(self, drain: bool = False) -> Iterator[Timed]:
        """``pop_ready`` one item at a time: an item leaves its buffer only when it is handed
        out, so ``peek`` while handling it gives the item that follows it in the stream -- the
        same whichever way the release is cut into batches (an IMU push, a lockstep ack raising
        ``through_s``, the drain), which makes a look-ahead (the next IMU sample of a split
        step, a spike check) identical in the live node and in replay (rule 6).  Consume it
        fully before pushing again."""
        if self.newest_imu_s is None:
            return
        limit_s = self.newest_imu_s if drain else self.newest_imu_s - self.delay_s
        limit_us = time_key_us(limit_s)
        if not drain and self.through_s is not None:
            limit_us = min(limit_us, self.late_before_us(self.through_s) - 1)
        bufs = [self._buf[w] for w in WIRES]
        released = self.released
        while True:
            best: Timed | None = None
            for b in bufs:
                if b and b[0].t_us <= limit_us and (best is None or b[0] < best):
                    best = b[0]  # (tuple order = (t_us, rank, seq), the rule)
            if best is None:
                return
            bufs[best.rank].pop(0)
            self._last_key = (best.t_us, best.rank, best.seq)
            released[best.wire] += 1
            yield best

    def late_before_us(self, sent_after_s: float) -> int:
        """Lockstep (rule 6): an item sent after its source's ack ``sent_after_s`` is late below
        this key time."""
        return time_key_us(sent_after_s - self.delay_s)

    def peek(self, wire: str) -> Timed | None:
        """The next buffered (not yet released) item of one wire."""
        b = self._buf[wire]
        return b[0] if b else None

    def pending(self, wire: str) -> int:
        return len(self._buf[wire])


# ---------------------------------------------------------------------- output predictor


def dcm_body_to_enu(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Body (FRD) -> local ENU, the matrix of seed eq. 2.34 (``nav_computer.ins``), as an array."""
    return np.array(_seed_dcm_body_to_enu(roll_rad, pitch_rad, yaw_rad))


def euler_from_dcm_body_to_enu(c: np.ndarray) -> tuple[float, float, float]:
    """Inverse of ``dcm_body_to_enu`` (roll, pitch, yaw w.r.t. local level, yaw = true heading)."""
    # down row = -up row; north row = c[1]; east row = c[0]
    d20, d21, d22 = -c[2, 0], -c[2, 1], -c[2, 2]
    roll = math.atan2(d21, d22)
    pitch = -math.asin(max(-1.0, min(1.0, d20)))
    yaw = math.atan2(c[0, 0], c[1, 0]) % (2.0 * math.pi)
    return roll, pitch, yaw


def _vec3(v) -> tuple[float, float, float]:
    return tuple(v.tolist()) if type(v) is np.ndarray else (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class PredictedOutput:
    """The navigation output at the newest IMU time (ENU at the origin; ECEF not repeated)."""

    t_s: float
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    gyro_body_radps: np.ndarray
    horizon: NavSolution  # the estimator's solution it was predicted from


class OutputPredictor:
    """Predicts the horizon solution forward to the newest IMU sample in O(1) per sample.

    A free-running strapdown integration ("raw") runs on every newest IMU sample:
    ``C_raw <- C_raw R(gyro dt)``, ``dv_sf += C_raw f dt`` (specific force only), ``dp_sf += dv_sf
    dt``.
    With the estimator's solution at the horizon ``H`` and the raw state stored for that sample,
    ``dR = C_est(H) C_raw(H)^T`` and, over ``tau = now - H``:

        C(now) = dR C_raw(now)
        v(now) = v(H) + dR (dv_sf(now) - dv_sf(H)) + g tau
        p(now) = p(H) + v(H) tau + dR (dp_sf(now) - dp_sf(H) - dv_sf(H) tau) + g tau^2 / 2

    which is re-integration from H with the estimator's attitude, exact while dR is constant over
    the delay (both attitudes integrate the same gyros).  Earth rate and transport rate over the
    delay (< 1 mm) are neglected.

    Cost: the per-sample integration is pure-Python floats (the raw attitude a unit quaternion,
    the exact rotation of each gyro increment), about 3 us; the numpy products of the formulas
    above run only when ``output()`` is read (at the MAVLink rates).
    """

    def __init__(self, gravity_enu_mps2: np.ndarray, capacity: int = 4000):
        self.g = np.asarray(gravity_enu_mps2, dtype=float)
        self.capacity = capacity
        self._q = (1.0, 0.0, 0.0, 0.0)
        self._c = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        self._dv = (0.0, 0.0, 0.0)
        self._dp = (0.0, 0.0, 0.0)
        self._hist: deque[tuple[int, tuple, tuple, tuple]] = deque(maxlen=capacity)
        self._anchor: tuple[float, NavSolution, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray] | None = None
        self._t_s: float | None = None
        self._gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._cached: PredictedOutput | None = None

    def on_newest_imu(self, imu: ImuSample) -> None:
        t = imu.t_s
        if self._t_s is not None and t <= self._t_s:
            return
        dt = imu.dt_s if self._t_s is not None else 0.0
        ax, ay, az = _vec3(imu.accel_body_mps2)
        gx, gy, gz = self._gyro = _vec3(imu.gyro_body_radps)
        c0, c1, c2 = self._c
        fe = c0[0] * ax + c0[1] * ay + c0[2] * az
        fn = c1[0] * ax + c1[1] * ay + c1[2] * az
        fu = c2[0] * ax + c2[1] * ay + c2[2] * az
        ve, vn, vu = self._dv
        pe, pn, pu = self._dp
        h = 0.5 * dt * dt
        self._dp = (pe + ve * dt + fe * h, pn + vn * dt + fn * h, pu + vu * dt + fu * h)
        self._dv = (ve + fe * dt, vn + fn * dt, vu + fu * dt)
        if gx or gy or gz:
            self._q = quat_normalise(quat_mul(self._q, quat_from_rotvec(gx * dt, gy * dt, gz * dt)))
            self._c = quat_to_dcm(self._q)
        self._t_s = t
        self._cached = None
        self._hist.append((time_key_us(t), self._c, self._dv, self._dp))

    def on_horizon(self, t_s: float, sol: NavSolution, pos_enu_m: np.ndarray,
                   vel_enu_mps: np.ndarray) -> None:
        """Anchor the prediction on the estimator's solution at IMU sample time ``t_s``."""
        key = time_key_us(t_s)
        hist = self._hist
        while hist and hist[0][0] < key:
            hist.popleft()
        if not hist or hist[0][0] != key:
            return  # sample not seen as newest (cannot happen when fed in order); keep old anchor
        _, c_raw, dv, dp = hist[0]
        c_est = dcm_body_to_enu(sol.roll_rad, sol.pitch_rad, sol.yaw_rad)
        d_r = c_est @ np.array(c_raw).T
        self._anchor = (t_s, sol, np.asarray(pos_enu_m, float), np.asarray(vel_enu_mps, float),
                        d_r, np.array(dv), np.array(dp))
        self._cached = None

    def output(self) -> PredictedOutput | None:
        if self._anchor is None or self._t_s is None:
            return None
        if self._cached is not None:
            return self._cached
        t_h, sol, p_h, v_h, d_r, dv_h, dp_h = self._anchor
        tau = self._t_s - t_h
        c_now = d_r @ np.array(self._c)
        v = v_h + d_r @ (np.array(self._dv) - dv_h) + self.g * tau
        p = (p_h + v_h * tau + d_r @ (np.array(self._dp) - dp_h - dv_h * tau)
             + 0.5 * self.g * tau * tau)
        roll, pitch, yaw = euler_from_dcm_body_to_enu(c_now)
        self._cached = PredictedOutput(self._t_s, p, v, roll, pitch, yaw, np.array(self._gyro), sol)
        return self._cached
