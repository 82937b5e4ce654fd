"""IMU plausibility checks, apart from predict and fuse (PX4 EKF2 / ArduPilot habit: the sensor
is judged before the filter uses it).  Issue 7: a device fault keeps the CAN CRC valid, so only
these checks (and the filter's innovations) can catch it.

Two places, both in measurement time so a replay of the wires gives the same verdicts:

``on_newest(w, s)`` -- every decoded sample as it arrives (causal, newest first):
  * wire validity: ``accel_valid`` / ``gyro_valid`` / ``heading_valid`` bits, saturation bits;
  * stuck: a real MEMS / tactical sensor with white noise of sigma >> 1 LSB never repeats the
    identical word: one axis with the same value for ``stuck_samples`` consecutive samples =
    that sensor is stuck (probability of a false alarm for the tactical grade at 200 Hz, sigma
    ~ 300 LSB per sample: ~(1/750)^19 per window, i.e. never).  Armed per axis only once the
    stream has shown its noise: an axis whose word changed at >= 90 % of the first
    ``arm_samples`` consecutive samples (a noiseless simulated sensor never arms it);
  * implausible (garbage): ``implausible_jumps`` sample-to-sample jumps above the spike
    threshold within ``implausible_window`` samples, or a value beyond the vehicle envelope;
  * vibration metric (PX4 ``accel/gyro_vibration_metric``: high-passed delta velocity / delta
    angle magnitude): per axis ``sqrt(EMA(d^2) / 2)`` of the first difference ``d`` of the
    sample values, time constant ``vibe_tau_s``; for white noise it reads the per-sample noise
    sigma.  Above ``vibe_gyro_radps`` or ``vibe_accel_mps2`` for ``vibe_hold_s`` without a
    break -> "vibration high".  Vibration is a sustained condition; the hold keeps a transient
    off it: at touchdown the gear's impact moves the gyro metric above 0.003 rad/s for up to
    0.71 s (approach seeds 7-26: 7 of 20 nominal landings raised "vibration high" without a
    hold, none with 1 s; the same persistence rule as ArduPilot's EKF check, 1 s of bad
    variances before a failure).
  A sensor found bad opens a *bad interval* from the sample where the fault began (the first
  sample of the identical run, the first implausible jump): the fusion horizon lags the newest
  sample (0.2 s = 40 samples at 200 Hz), so samples already buffered but not yet fused are
  still replaced.  It closes at the first good sample after the sensor recovered.

``at_horizon(s, prev, nxt)`` -- when the fusion horizon releases a sample: inside a bad interval
  the sensor's value is replaced by the last good value (zero-order hold) and reported as
  *unmeasured* (the predictor then inflates its process noise, ``ekf_predict``); outside, a
  single-sample spike (the sample differs from both neighbours by more than the spike
  threshold while the neighbours agree) is replaced by the mean of its neighbours and counted.
  The next sample is known at the horizon (it is buffered), so the spike test needs no delay.

Thresholds (stated; reference: the approach recording of the tactical grade, seed 7, where the
largest clean sample-to-sample change was 0.81 m/s^2 (z) and 0.009 rad/s, the clean vibration
metric 0.11 m/s^2 (z, airframe) and 0.0007 rad/s per axis): spike 5 m/s^2 and 0.2 rad/s;
vibration 0.5 m/s^2 and 0.003 rad/s (about 4x the clean figures; a tenfold gyro noise reads
~0.005 rad/s).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from nav_computer.types import ImuSample

SENSORS = ("accel", "gyro")


@dataclass(frozen=True)
class ImuCheckConfig:
    stuck_samples: int = 20  # identical consecutive words on one axis = stuck (0.1 s at 200 Hz)
    arm_samples: int = 200  # the stuck test is armed once an axis has shown its noise
    spike_accel_mps2: float = 5.0  # sample-to-sample jump beyond any flight signal
    spike_gyro_radps: float = 0.2
    implausible_jumps: int = 6  # jumps within the window = garbage (two spikes make only 4)
    implausible_window: int = 20
    good_samples_to_clear: int = 40  # a bad sensor is good again after this many good samples
    max_accel_mps2: float = 80.0  # vehicle envelope (8 g), inside the device range
    max_gyro_radps: float = 4.0  # ~230 deg/s, inside the device range (8 rad/s)
    vibe_tau_s: float = 0.5
    vibe_accel_mps2: float = 0.5
    vibe_gyro_radps: float = 0.003
    vibe_clear_ratio: float = 0.7  # hysteresis: cleared below this fraction of the threshold
    vibe_hold_s: float = 1.0  # above the threshold this long without a break = vibration high


@dataclass(frozen=True)
class CheckEvent:
    """A change of a check's verdict, for STATUSTEXT."""

    t_s: float
    key: str  # e.g. "accel:stuck", "gyro:implausible", "vibration"
    on: bool
    text: str


class _SensorState:
    __slots__ = ("name", "last", "same", "jumps", "reasons", "good_run", "vib_ms", "sat_count",
                 "compared", "changed", "armed")

    def __init__(self, name: str):
        self.name = name
        self.last: tuple[float, float, float] | None = None
        self.same = [0, 0, 0]
        self.jumps: list[int] = []  # sample indices of recent implausible jumps
        self.reasons: dict[str, float] = {}  # reason -> onset time (s)
        self.good_run = 0
        self.vib_ms = [0.0, 0.0, 0.0]  # EMA of the squared first difference, per axis
        self.sat_count = 0
        self.compared = 0
        self.changed = [0, 0, 0]
        self.armed: list[bool] | None = None  # per axis, decided after arm_samples


class ImuChecks:
    """Plausibility of the accelerometer and gyro (and the heading reference's valid bit)."""

    def __init__(self, rate_hz: float = 200.0, config: ImuCheckConfig | None = None):
        self.cfg = config or ImuCheckConfig()
        self.rate_hz = float(rate_hz)
        self._alpha = 1.0 - math.exp(-1.0 / (self.cfg.vibe_tau_s * self.rate_hz))
        self._s = {n: _SensorState(n) for n in SENSORS}
        self._n = 0
        self._t_last: float | None = None
        # bad intervals per sensor: [start_s, end_s] (end None while open)
        # per sensor: bad intervals [start_s, end_s], end_s None while open
        self._bad: dict[str, list[list[Any]]] = {n: [] for n in SENSORS}
        self._held: dict[str, tuple[float, ...] | None] = {n: None for n in SENSORS}
        self.heading_ok = True
        self.vibration_high = False
        self._vibe_above_since: float | None = None  # first sample of the current exceedance
        self.events: list[CheckEvent] = []
        self.counts: Counter[str] = Counter()
        self.first_alert_s: dict[str, float] = {}

    # ------------------------------------------------------------------ newest sample
    def on_newest(self, w, s: ImuSample) -> list[CheckEvent]:
        """Judge the newest decoded sample ``s`` (``w``: its wire sample with the status bits,
        or None).  Returns the verdict changes (also kept in ``events``)."""
        out: list[CheckEvent] = []
        t = s.t_s
        self._n += 1
        cfg = self.cfg
        vals = {"accel": s.accel_body_mps2, "gyro": s.gyro_body_radps}
        valid = {"accel": True if w is None else bool(w.accel_valid),
                 "gyro": True if w is None else bool(w.gyro_valid)}
        sat = {"accel": False if w is None else bool(w.accel_saturated),
               "gyro": False if w is None else bool(w.gyro_saturated)}
        limits = {"accel": (cfg.spike_accel_mps2, cfg.max_accel_mps2),
                  "gyro": (cfg.spike_gyro_radps, cfg.max_gyro_radps)}
        gap = self._t_last is not None and t - self._t_last > 1.5 / self.rate_hz
        self._t_last = t
        for name in SENSORS:
            v = vals[name]
            x = (float(v[0]), float(v[1]), float(v[2]))
            out += self._judge_sensor(name, t, x, valid[name], sat[name], gap, *limits[name])
        # heading reference: its valid bit only (used at alignment, flagged as the MAG bit)
        hv = True if w is None else bool(w.heading_valid)
        if hv != self.heading_ok:
            self.heading_ok = hv
            out.append(self._ev(t, "heading:invalid", not hv,
                                "IMU heading invalid" if not hv else "IMU heading ok"))
        out += self._judge_vibration(t)
        return out

    def _judge_sensor(self, name: str, t: float, x: tuple[float, float, float], valid: bool,
                      saturated: bool, gap: bool, jump_thr: float,
                      envelope: float) -> list[CheckEvent]:
        """One sensor's verdicts on its newest value ``x``: invalid, stuck, implausible."""
        cfg = self.cfg
        st = self._s[name]
        out: list[CheckEvent] = []
        bad_now: dict[str, bool] = {"invalid": not valid}
        if saturated:
            st.sat_count += 1
        # stuck: identical words (a gap breaks the run: nothing was compared)
        if st.last is not None and not gap and valid:
            for k in range(3):
                st.same[k] = st.same[k] + 1 if x[k] == st.last[k] else 0
            if st.armed is None:
                st.compared += 1
                for k in range(3):
                    st.changed[k] += x[k] != st.last[k]
                if st.compared >= cfg.arm_samples:
                    st.armed = [c >= 0.9 * st.compared for c in st.changed]
        else:
            st.same = [0, 0, 0]
        arm = st.armed
        run = 0 if arm is None else max(st.same[k] if arm[k] else 0 for k in range(3))
        bad_now["stuck"] = run + 1 >= cfg.stuck_samples
        # implausible: repeated jumps, or beyond the vehicle envelope
        was_bad = bool(st.reasons)
        if st.last is not None and not gap and valid:
            d = (x[0] - st.last[0], x[1] - st.last[1], x[2] - st.last[2])
            if max(abs(d[0]), abs(d[1]), abs(d[2])) > jump_thr:
                st.jumps.append(self._n)  # a jump: spike or garbage, not vibration
            elif not was_bad:  # vibration metric: high-passed (first difference) per axis
                vm = st.vib_ms
                a = self._alpha
                for k in range(3):
                    vm[k] += a * (d[k] * d[k] - vm[k])
        while st.jumps and st.jumps[0] <= self._n - cfg.implausible_window:
            st.jumps.pop(0)
        beyond = max(abs(x[0]), abs(x[1]), abs(x[2])) > envelope
        bad_now["implausible"] = valid and (len(st.jumps) >= cfg.implausible_jumps or beyond)
        st.last = x if valid else st.last
        # onset times: where the fault began (the buffered samples after it are replaced)
        onset = {"invalid": t, "stuck": t - run / self.rate_hz,
                 "implausible": t - (self._n - st.jumps[0]) / self.rate_hz if st.jumps else t}
        any_bad = any(bad_now.values())
        st.good_run = 0 if any_bad else st.good_run + 1
        for reason, b in bad_now.items():
            was = reason in st.reasons
            if b and not was:
                st.reasons[reason] = onset[reason]
                self._open(name, onset[reason])
                out.append(self._ev(t, f"{name}:{reason}", True, f"IMU {name} {reason}"))
            elif was and not b and st.good_run >= (1 if reason == "invalid"
                                                   else cfg.good_samples_to_clear):
                del st.reasons[reason]
                out.append(self._ev(t, f"{name}:{reason}", False, f"IMU {name} {reason}: ok"))
        if not st.reasons:
            self._close(name, t)
        return out

    def _judge_vibration(self, t: float) -> list[CheckEvent]:
        """High vibration on either sensor (with a clear ratio below the threshold)."""
        cfg = self.cfg
        vx, vg = self.vibration_metrics()
        above = max(vx) > cfg.vibe_accel_mps2 or max(vg) > cfg.vibe_gyro_radps
        since = (self._vibe_above_since if self._vibe_above_since is not None else t) \
            if above else None
        self._vibe_above_since = since
        high = since is not None and t - since >= cfg.vibe_hold_s - 1e-9
        low = (max(vx) < cfg.vibe_clear_ratio * cfg.vibe_accel_mps2
               and max(vg) < cfg.vibe_clear_ratio * cfg.vibe_gyro_radps)
        if high and not self.vibration_high:
            self.vibration_high = True
            return [self._ev(t, "vibration", True, "IMU vibration high")]
        if self.vibration_high and low:
            self.vibration_high = False
            return [self._ev(t, "vibration", False, "IMU vibration ok")]
        return []

    def _ev(self, t: float, key: str, on: bool, text: str) -> CheckEvent:
        e = CheckEvent(t, key, on, text)
        self.events.append(e)
        if on:
            self.counts[key] += 1
            self.first_alert_s.setdefault(key, t)
        return e

    def _open(self, name: str, t0: float) -> None:
        iv = self._bad[name]
        if iv and iv[-1][1] is None:
            iv[-1][0] = min(iv[-1][0], t0)
            return
        iv.append([t0, None])

    def _close(self, name: str, t: float) -> None:
        iv = self._bad[name]
        if iv and iv[-1][1] is None:
            iv[-1][1] = t

    # ------------------------------------------------------------------ state
    def bad(self, name: str) -> bool:
        """The sensor is judged bad now (newest sample)."""
        return bool(self._s[name].reasons)

    def reasons(self, name: str) -> tuple[str, ...]:
        return tuple(sorted(self._s[name].reasons))

    def vibration_metrics(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(accel per axis m/s^2, gyro per axis rad/s): per-sample high-frequency sigma."""
        va = tuple(math.sqrt(max(0.0, m) / 2.0) for m in self._s["accel"].vib_ms)
        vg = tuple(math.sqrt(max(0.0, m) / 2.0) for m in self._s["gyro"].vib_ms)
        return va, vg  # type: ignore[return-value]

    def saturation_count(self, name: str) -> int:
        return self._s[name].sat_count

    def held_at(self, name: str, t: float) -> bool:
        """The sensor's value at time ``t`` (not yet fused) will be replaced by a held value."""
        return self._in_bad(name, t)

    def _in_bad(self, name: str, t: float) -> bool:
        iv = self._bad[name]
        eps = 1e-7
        while iv and iv[0][1] is not None and iv[0][1] <= t - eps:
            iv.pop(0)  # passed by the horizon
        for a, b in iv:
            if a - eps <= t and (b is None or t < b - eps):
                return True
        return False

    # ------------------------------------------------------------------ at the fusion horizon
    def at_horizon(self, s: ImuSample, prev: ImuSample | None,
                   nxt: ImuSample | None) -> tuple[ImuSample, bool, bool]:
        """The sample to fuse and whether its accel / gyro is unmeasured (held)."""
        un = {}
        vals = {"accel": s.accel_body_mps2, "gyro": s.gyro_body_radps}
        thr = {"accel": self.cfg.spike_accel_mps2, "gyro": self.cfg.spike_gyro_radps}
        for name in SENSORS:
            if self._in_bad(name, s.t_s):
                held = self._held[name]
                un[name] = True
                self.counts[f"{name}:held_samples"] += 1
                if held is None and prev is not None:  # nothing good fused yet: the previous
                    held = tuple(float(x) for x in (prev.accel_body_mps2 if name == "accel"
                                                    else prev.gyro_body_radps))
                if held is not None:
                    vals[name] = np.array(held, dtype=float)
                continue
            un[name] = False
            v = vals[name]
            if prev is not None and nxt is not None:
                p = prev.accel_body_mps2 if name == "accel" else prev.gyro_body_radps
                n = nxt.accel_body_mps2 if name == "accel" else nxt.gyro_body_radps
                d1 = v - p
                d2 = v - n
                hit = (
                    (np.abs(d1) > thr[name])
                    & (np.abs(d2) > thr[name])
                    & (np.sign(d1) == np.sign(d2))
                    & (np.abs(n - p) < 0.5 * thr[name])
                )
                if hit.any():
                    fixed = np.where(hit, 0.5 * (p + n), v)
                    vals[name] = fixed
                    self.counts[f"{name}:spikes_rejected"] += 1
            self._held[name] = tuple(float(x) for x in vals[name])
        if vals["accel"] is not s.accel_body_mps2 or vals["gyro"] is not s.gyro_body_radps:
            s = replace(s, accel_body_mps2=vals["accel"], gyro_body_radps=vals["gyro"])
        return s, un["accel"], un["gyro"]

    def report(self) -> dict:
        va, vg = self.vibration_metrics()
        return {"counts": dict(sorted(self.counts.items())),
                "first_alert_s": dict(sorted(self.first_alert_s.items())),
                "events": [{"t_s": e.t_s, "key": e.key, "on": e.on, "text": e.text}
                           for e in self.events[:200]],
                "vibration_accel_mps2": list(va), "vibration_gyro_radps": list(vg),
                "saturation": {n: self._s[n].sat_count for n in SENSORS}}
