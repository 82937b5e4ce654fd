"""Is a ground station listening?  The HEARTBEATs of MAV_TYPE_GCS senders, on the wall clock.

A GCS is a real link even when the bench runs faster than real time, so its silence is judged in
wall seconds (``time.monotonic``), as an autopilot judges its datalink (PX4 COM_DL_LOSS_T,
ArduPilot FS_GCS_TIMEOUT): lost once no GCS HEARTBEAT came for ``loss_s`` after one had come;
regained at the next.  Before the first one nothing is judged (a bench without a GCS is not a
lost link).  The nav computer says so on STATUSTEXT (``NavComputer.poll_mavlink``)."""

from __future__ import annotations


class GcsLink:
    def __init__(self) -> None:
        self.last_heard_s: float | None = None  # monotonic s of the last GCS HEARTBEAT
        self.lost = False
        self.heartbeats = 0
        self.losses = 0

    def heard(self, now_s: float) -> None:
        self.last_heard_s = now_s
        self.heartbeats += 1

    def judge(self, now_s: float, loss_s: float) -> bool | None:
        """True when the link is newly lost, False when newly regained, None otherwise."""
        if self.last_heard_s is None:
            return None
        lost = now_s - self.last_heard_s > loss_s
        if lost == self.lost:
            return None
        self.lost = lost
        if lost:
            self.losses += 1
        return lost

    def report(self) -> dict:
        return {"gcs_heartbeats": self.heartbeats, "gcs_link_losses": self.losses,
                "gcs_link_lost": self.lost}
