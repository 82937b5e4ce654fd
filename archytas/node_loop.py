"""The part both GNSS emulator nodes share: follow truth on Zenoh, fire receiver epochs exactly
at GPS-time epoch boundaries (k / rate_hz), ack lockstep, stop at the end of the scenario.

Kept here (not in either emulator) so the rover and the reference station run the same loop;
``EpochScheduler`` is testable without a bus.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from archytas.contracts import keys
from archytas.contracts.truth import TruthDecodeError, TruthState, decode_truth
from archytas.gpstime import SECONDS_PER_WEEK


def truth_gps_s(ts: TruthState) -> float:
    return ts.gps_week * SECONDS_PER_WEEK + ts.gps_tow_s


class EpochScheduler:
    """Epochs at t = k / rate_hz in GPS time (integer k).  ``due(t_truth)`` returns the epoch
    times in (last, t_truth] (tolerance 1 us): truth at 200 Hz hits every 1-10 Hz epoch."""

    def __init__(self, rate_hz: float):
        if not 0 < rate_hz <= 10:
            raise ValueError("GNSS rate must be in (0, 10] Hz")
        self.rate_hz = float(rate_hz)
        self._next_k: int | None = None

    def due(self, t_gps_s: float) -> list[float]:
        k_now = math.floor(t_gps_s * self.rate_hz + 1e-6)
        if self._next_k is None:
            # first epoch: the boundary at or after the first truth sample
            self._next_k = math.ceil(t_gps_s * self.rate_hz - 1e-6)
        out = []
        while self._next_k <= k_now:
            out.append(self._next_k / self.rate_hz)
            self._next_k += 1
        return out


@dataclass
class AntennaState:
    t_gps_s: float
    pos_ecef_m: np.ndarray
    vel_ecef_mps: np.ndarray
    lat_rad: float
    lon_rad: float
    alt_m: float
    attitude_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw (truth)


def antenna_at(ts: TruthState, t_gps_s: float) -> AntennaState:
    """Antenna state at epoch time t (truth sample at or just after t, moved back along its
    velocity by the few ms between them).  The attitude is the sample's (body-frame sky masks:
    wing shadowing follows heading and bank)."""
    dt = t_gps_s - truth_gps_s(ts)
    v = np.asarray(ts.ant_vel_ecef_mps, dtype=float)
    p = np.asarray(ts.ant_pos_ecef_m, dtype=float) + v * dt
    return AntennaState(t_gps_s, p, v, ts.ant_lat_rad, ts.ant_lon_rad, ts.ant_alt_m,
                        (ts.roll_rad, ts.pitch_rad, ts.yaw_rad))


class SilentUntilResume:
    """A restarted emulator (launcher ``process_kill``, ``ARCHYTAS_DOWN_UNTIL_SIM_S``) stays
    silent until the sim time it comes back at, so the outage lasts as long in sim time as in
    real time; the truth before it is still acked (the lockstep clock) but produces nothing.
    Wraps the node's ``on_truth``; ``report()`` is None for a process that was not restarted."""

    def __init__(self, on_truth: Callable[[TruthState], None]):
        from archytas.clock import restart_from_env

        _, self.down_until_s = restart_from_env()
        self._on_truth = on_truth
        self.skipped = 0

    def __call__(self, ts: TruthState) -> None:
        if self.down_until_s is not None and ts.t_s < self.down_until_s - 1e-9:
            self.skipped += 1
            return
        self._on_truth(ts)

    def report(self) -> dict | None:
        if self.down_until_s is None:
            return None
        return {"down_until_sim_s": self.down_until_s, "truth_skipped": self.skipped}


def run_truth_loop(session, node: str, lockstep: bool,
                   on_truth: Callable[[TruthState], None], idle_timeout_s: float = 600.0,
                   ack_period_s: float | None = None,
                   stop: threading.Event | None = None,
                   frames_sent: Callable[[], int] | None = None) -> dict:
    """Subscribe to truth, call ``on_truth`` for each sample in order, ack it (lockstep), and
    return when the flight node has said Done and every sample up to its final time has been
    processed.  Returns loop statistics.

    ``frames_sent``: a node with a device wire besides Zenoh (the IMU's CAN) gives how many
    frames it has put on it; each ack carries the count (``contracts.clock.Ack.frames``).

    ``stop`` ends the loop early (``stats["stopped"] = STOPPED_BY_SIGNAL``); without one, SIGTERM
    and SIGINT set the loop's own for its duration (``archytas.runio.stop_on_signals``), so a
    node stopped by the launcher, compose or Ctrl-C returns normally and writes its report."""
    from archytas.runio import stop_on_signals

    with stop_on_signals(stop) as ev:
        return _truth_loop(session, node, on_truth, idle_timeout_s, ack_period_s, ev,
                           frames_sent)


STOPPED_BY_SIGNAL = "stop requested (SIGTERM / SIGINT)"


def _truth_loop(session, node: str, on_truth: Callable[[TruthState], None],
                idle_timeout_s: float, ack_period_s: float | None,
                stop: threading.Event, frames_sent: Callable[[], int] | None = None) -> dict:
    from archytas.clock import LockstepClient

    q: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber(keys.TRUTH, lambda s: q.put(s.payload.to_bytes()))
    client = LockstepClient(session, node) if ack_period_s is None else \
        LockstepClient(session, node, period_s=ack_period_s)
    stats = {"truth_samples": 0, "truth_rejected": 0, "last_sim_t_s": None}
    last_activity = time.monotonic()
    done_seen: float | None = None
    try:
        while True:
            if stop.is_set():
                stats["stopped"] = STOPPED_BY_SIGNAL
                break
            try:
                payload = q.get(timeout=0.2)
            except queue.Empty:
                if client.done.is_set():
                    fin = client.final_time_s
                    last = stats["last_sim_t_s"]
                    if done_seen is None:
                        done_seen = time.monotonic()
                    if fin is None or (last is not None and last >= fin - 1e-6):
                        break  # every truth sample up to the final time has been processed
                    if time.monotonic() - done_seen > 5.0:
                        stats["stopped"] = "done without the final truth sample"
                        break
                if time.monotonic() - last_activity > idle_timeout_s:
                    stats["stopped"] = "idle timeout"
                    break
                continue
            last_activity = time.monotonic()
            try:
                ts = decode_truth(payload)
            except TruthDecodeError:
                stats["truth_rejected"] += 1
                continue
            on_truth(ts)
            stats["truth_samples"] += 1
            stats["last_sim_t_s"] = ts.t_s
            client.ack(ts.t_s, frames=None if frames_sent is None else frames_sent())
    finally:
        client.ack(stats["last_sim_t_s"] or 0.0, force=True,
                   frames=None if frames_sent is None else frames_sent())
        sub.undeclare()
        client.close()
    return stats
