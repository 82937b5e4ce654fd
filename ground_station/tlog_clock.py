"""tlog stamps in simulated time, so that a replay of ``telemetry.tlog`` (MAVProxy, QGroundControl,
pymavlink) plays at the flight's own speed whatever the bench's speed (fast mode runs several
times real time; reception wall time would make the replay that much faster).

Stamp of a packet = the scenario's start (UTC, UNIX seconds) + the packet's ``time_boot_ms``:
the nav computer sets ``time_boot_ms`` to sim time since the scenario start
(``nav_computer/mavlink_out.py``), so that is the packet's simulated UTC.  A packet without
``time_boot_ms`` (HEARTBEAT, SYS_STATUS, STATUSTEXT, PARAM_VALUE, GPS_RAW_INT's ``time_usec``
aside) takes the newest stamp so far; before any timed packet, the scenario start.  Stamps never
decrease (a tlog is read as a time series): a packet timed earlier than the newest stamp (the
solution at the fusion horizon behind a later one) keeps the newest.
"""

from __future__ import annotations


class SimTimeStamper:
    def __init__(self, epoch_unix_s: float):
        self.epoch_unix_s = float(epoch_unix_s)
        self.last_unix_s = self.epoch_unix_s
        self.timed = 0
        self.held = 0  # timed packets stamped with the newest stamp because theirs was older

    def unix_s(self, msg) -> float:
        t_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(t_ms, int) and not isinstance(t_ms, bool) and t_ms >= 0:
            self.timed += 1
            stamp = self.epoch_unix_s + t_ms / 1000.0
            if stamp >= self.last_unix_s:
                self.last_unix_s = stamp
            else:
                self.held += 1
        return self.last_unix_s
