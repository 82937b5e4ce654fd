"""The wire watchdog: loss of a wire judged in sim time, one flag per wire.

- ``imu_lost``: no IMU sample has *arrived* for ``imu_lost_after_s`` of bench time;
  ``imu_late``: samples arrive, but their time is more than that behind the bench clock (a
  delayed or jittered CAN link).
- ``gnss_lost``: no rover epoch for ``gnss_lost_epochs`` epoch intervals; ``dgps_link_lost``: no
  base epoch likewise (base epochs arrive the datalink latency after their tag);
  ``dgps_stale``: the corrections in use older than ``dgps_max_age_s``.
- ``imu_status_bad``: the IMU's own status word.

The GNSS wires are judged on the GNSS sources' clock: in lockstep the IMU may run up to the window
(0.5 s) ahead of the receivers, so an epoch not yet *published* is not missing (measured:
0.1-0.25 s "GNSS lost" flickers under load without this).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

IMU_LOST_AFTER_S = 0.2  # no CAN sample for this long (sim) = IMU lost
# no rover epoch for this many epoch intervals = GNSS lost: 0.3 interval of slack for delivery
# jitter; in fast mode the sources' lockstep clock may lag the IMU by up to the 0.5 s window,
# so the alert lands within 0.3 + 0.5 s of the first missing epoch (the catalogue's bound: 1 s)
GNSS_LOST_EPOCHS = 1.3

TEXTS = {"imu_lost": ("IMU lost: no CAN samples", "IMU regained"),
         "imu_late": ("IMU late: samples behind the clock", "IMU on time"),
         "gnss_lost": ("GNSS lost: no rover epochs", "GNSS rover epochs regained"),
         "dgps_link_lost": ("DGPS link: no new corrections", "DGPS link: corrections flowing"),
         "dgps_stale": ("DGPS corrections stale", "DGPS corrections fresh"),
         "imu_status_bad": ("IMU status bad", "IMU status ok")}


class EpochTrack:
    """The newest measurement time of an epoch wire and its interval (learned from successive
    epochs, capped at 5 s): the wire is overdue when no epoch is newer than ``n`` intervals."""

    def __init__(self, interval_s: float) -> None:
        self.last_t: float | None = None
        self.interval_s = interval_s

    def push(self, t_s: float) -> None:
        last = self.last_t
        if last is not None and t_s > last:
            self.interval_s = min(t_s - last, 5.0)
        if last is None or t_s > last:
            self.last_t = t_s

    def overdue(self, now_s: float, n: float) -> bool:
        return self.last_t is not None and now_s - self.last_t > n * self.interval_s


@dataclass(frozen=True)
class WireChange:
    wire: str
    on: bool

    @property
    def text(self) -> str:
        on, off = TEXTS[self.wire]
        return on if self.on else off


class WireWatchdog:
    def __init__(self, gnss_rate_hz: float) -> None:
        self.imu_lost_after_s = IMU_LOST_AFTER_S
        self.gnss_lost_epochs = GNSS_LOST_EPOCHS
        self.rover_epochs = EpochTrack(1.0 / gnss_rate_hz)  # rover RXM-RAWX times
        self.base_epochs = EpochTrack(1.0 / gnss_rate_hz)  # RTCM 1004 (DGPS link)
        self.state: dict[str, bool] = {k: False for k in TEXTS}

    def judge(self, *, t_s: float, clock_s: float, newest_imu_s: float | None,
              imu_arrived_s: float | None, imu_ever: bool, gnss_through_s: float | None,
              use_dgps: bool, base_latency_s: float, dgps_max_age_s: float,
              correction_age_s: Callable[[float], float | None],
              imu_status_ok: bool | None) -> list[WireChange]:
        """The flags at ``t_s`` (``clock_s``: the bench clock, never behind ``t_s``); the
        changes since the last judgement.  ``imu_status_ok`` None: no new sample (keep the
        flag)."""
        arrived = imu_arrived_s if imu_arrived_s is not None else newest_imu_s
        imu_lost = arrived is None or clock_s - arrived > self.imu_lost_after_s
        if newest_imu_s is None and not imu_ever:
            imu_lost = False  # nothing ever received: "initialising", not "lost"
        imu_late = (not imu_lost and newest_imu_s is not None
                    and clock_s - newest_imu_s > self.imu_lost_after_s)
        g = t_s if gnss_through_s is None else min(t_s, gnss_through_s)
        link_lost = use_dgps and self.base_epochs.overdue(g - base_latency_s,
                                                          self.gnss_lost_epochs)
        imu_bad = (not imu_status_ok) if imu_status_ok is not None else self.state["imu_status_bad"]
        age = correction_age_s(g)
        stale = age is not None and age > dgps_max_age_s and use_dgps
        new = {"imu_lost": imu_lost, "imu_late": imu_late,
               "gnss_lost": self.rover_epochs.overdue(g, self.gnss_lost_epochs),
               "dgps_link_lost": link_lost, "dgps_stale": stale, "imu_status_bad": bool(imu_bad)}
        changes = [WireChange(k, v) for k, v in new.items() if v != self.state[k]]
        self.state = new
        return changes
