"""The estimator's prediction at the fusion horizon: IMU plausibility applied, split steps to a
GNSS epoch between two samples, and IMU gaps spanned.

- ``predict(sample)``: the horizon's next IMU sample, after ``ImuChecks.at_horizon`` (held
  sensors, single-sample spikes: the next sample is buffered, so the spike test needs no extra
  delay); ``dt`` = time since the last prediction, so a split step is accounted for.
- ``predict_to(t)``: a GNSS epoch between two samples: the state is predicted to the epoch with
  the next sample's rates (zero-order hold; a sensor judged bad keeps its held value).
- Across a gap in the IMU stream (longer than 1.5 sample intervals: lost samples, bus-off, a
  starved bus) the state and covariance are propagated over the whole gap in pieces of at most
  ``GAP_PIECE_S``, rates interpolated linearly from the last sample before the gap to the next,
  and the estimator is told the input is unmeasured (``Estimator.mark_unmeasured``) so its
  covariance grows with the gap; a held sensor likewise.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import replace

from nav_computer.estimators.checks.imu import ImuChecks
from nav_computer.horizon import time_key_us
from nav_computer.types import Estimator, ImuSample

GAP_PIECE_S = 0.01  # an IMU gap is propagated in pieces of at most this


class ImuPropagation:
    def __init__(self, estimator: Estimator, checks: ImuChecks, nominal_dt_s: float,
                 peek_next: Callable[[], ImuSample | None], fusion: Counter[str]) -> None:
        self.estimator = estimator
        self.checks = checks
        self.nominal_dt_s = nominal_dt_s
        self.peek_next = peek_next  # the next IMU sample waiting in the horizon, if any
        self.fusion = fusion
        self.last_pred_t: float | None = None
        self.last_imu: ImuSample | None = None
        self._raw_prev: ImuSample | None = None
        self.hold_since: dict[str, float | None] = {"accel": None, "gyro": None}
        self.gaps = 0
        self.gap_max_s = 0.0

    def predict(self, s: ImuSample) -> ImuSample:
        """One horizon sample; returns it as used (plausibility applied, ``dt_s`` adjusted)."""
        raw = s
        s, un_a, un_g = self.checks.at_horizon(s, self._raw_prev, self.peek_next())
        self._raw_prev = raw
        hs = self.hold_since
        hs["accel"] = (hs["accel"] if hs["accel"] is not None else s.t_s - s.dt_s) if un_a else None
        hs["gyro"] = (hs["gyro"] if hs["gyro"] is not None else s.t_s - s.dt_s) if un_g else None
        if self.last_pred_t is not None:
            dt = s.t_s - self.last_pred_t
            if abs(dt - s.dt_s) > 1e-9:
                s = replace(s, dt_s=dt)
            last = self.last_imu
            if last is not None and s.t_s - last.t_s > 1.5 * self.nominal_dt_s:
                self.gaps += 1
                self.gap_max_s = max(self.gap_max_s, s.t_s - last.t_s)
            self._step_to(s, s.t_s)
        else:
            self.estimator.predict(s)
        self.last_pred_t = s.t_s
        self.last_imu = s
        self.fusion["imu_predicts"] += 1
        return s

    def predict_to(self, t_s: float) -> None:
        """Bring the estimator to ``t_s`` when it falls between two IMU samples (split step)."""
        if self.last_pred_t is None or time_key_us(t_s) <= time_key_us(self.last_pred_t):
            return
        nxt = self.peek_next()
        src = nxt if nxt is not None else self.last_imu
        if src is None:
            return
        last = self.last_imu
        if nxt is not None and last is not None:  # a sensor judged bad: its held value
            if self.checks.held_at("accel", src.t_s):
                src = replace(src, accel_body_mps2=last.accel_body_mps2)
            if self.checks.held_at("gyro", src.t_s):
                src = replace(src, gyro_body_radps=last.gyro_body_radps)
        self._step_to(src, t_s)
        self.last_pred_t = t_s
        self.fusion["imu_split_steps"] += 1

    def _step_to(self, src: ImuSample, t_s: float) -> None:
        """Predict from ``last_pred_t`` to ``t_s`` on ``src``'s inputs (module docstring)."""
        t0 = self.last_pred_t
        if t0 is None:
            return
        dt = t_s - t0
        if dt <= 0.0:
            return
        est = self.estimator
        hs = self.hold_since
        prev = self.last_imu
        gap_from = prev.t_s if prev is not None else t0
        if src.t_s - gap_from <= 1.5 * self.nominal_dt_s:
            ha, hg = hs["accel"], hs["gyro"]
            if ha is not None or hg is not None:
                est.mark_unmeasured(dt, t_s - ha if ha is not None else 0.0,
                                    t_s - hg if hg is not None else 0.0)
            est.predict(replace(src, t_s=t_s, dt_s=dt))
            return
        n = max(1, int(math.ceil(dt / GAP_PIECE_S - 1e-9)))
        span_s = src.t_s - gap_from
        for i in range(1, n + 1):
            tp = t0 + dt * i / n
            h = dt / n
            w = min(1.0, max(0.0, (tp - gap_from) / span_s)) if prev is not None else 1.0
            a = src.accel_body_mps2 if prev is None else prev.accel_body_mps2 + w * (
                src.accel_body_mps2 - prev.accel_body_mps2)
            g = src.gyro_body_radps if prev is None else prev.gyro_body_radps + w * (
                src.gyro_body_radps - prev.gyro_body_radps)
            age = tp - gap_from
            est.mark_unmeasured(h, age, age)
            est.predict(replace(src, t_s=tp, dt_s=h, accel_body_mps2=a, gyro_body_radps=g))
