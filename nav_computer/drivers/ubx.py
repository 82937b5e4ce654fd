"""Rover receiver driver: the UBX byte stream -> time-tagged messages through the shared codec
(``archytas.contracts.ubx.UbxDecoder``: Fletcher-8, lengths, message definitions).

Time tags (GPS seconds): RXM-RAWX = ``week * 604800 + rcvTow`` (its measurement time, on the
receiver's clock) while that is within half a week of the wire's previous tag; a week further
off (a receiver that resolved the broadcast 10-bit week in the wrong era: the 2019 rollover) is
not believed and rcvTow is taken in the week nearest the previous tag (``week_off`` says by how
many weeks the message's own week was off); NAV-PVT / NAV-SAT / NAV-CLOCK = their iTOW, the
week taken as the one that puts it nearest the previous tag of this wire; AID-HUI (no time of
its own) takes the tag of the next timed message (``nav_computer.drivers.stream``).  The first
reference is the scenario start.
"""

from __future__ import annotations

from archytas.contracts.ubx import IonoUtc, NavClock, NavPvt, NavSat, RawxEpoch, UbxDecoder
from archytas.gpstime import SECONDS_PER_WEEK
from nav_computer.drivers.framing import ubx_framer
from nav_computer.drivers.stream import TaggedStreamDriver


def resolve_tow(tow_s: float, ref_gps_s: float) -> float:
    """GPS seconds for a time of week, the week chosen nearest ``ref_gps_s``."""
    week = round((ref_gps_s - tow_s) / SECONDS_PER_WEEK)
    return week * SECONDS_PER_WEEK + tow_s


class UbxDriver(TaggedStreamDriver):
    def __init__(self, start_gps_s: float, decoder: UbxDecoder | None = None):
        super().__init__(start_gps_s, ubx_framer(), decoder or UbxDecoder())
        self.week_mismatches = 0  # RXM-RAWX whose week was not believed (module docstring)

    def report(self) -> dict:
        return {**super().report(), "rawx_week_mismatches": self.week_mismatches}

    def _tag(self, m) -> float | None:
        if isinstance(m, RawxEpoch):
            t = m.week * SECONDS_PER_WEEK + m.rcv_tow_s
            if abs(t - self._ref_s) > 0.5 * SECONDS_PER_WEEK:
                self.week_mismatches += 1
                return resolve_tow(m.rcv_tow_s, self._ref_s)
            return t
        if isinstance(m, (NavPvt, NavSat, NavClock)):
            return max(resolve_tow(m.itow_ms / 1000.0, self._ref_s), self._ref_s)
        return None  # IonoUtc and anything untimed: the next timed message's tag


def week_off(m: RawxEpoch, t_s: float) -> int:
    """Whole weeks by which a RAWX's own week differs from its tag ``t_s`` (0: believed)."""
    return round((m.week * SECONDS_PER_WEEK + m.rcv_tow_s - t_s) / SECONDS_PER_WEEK)


__all__ = ["IonoUtc", "NavClock", "NavPvt", "NavSat", "RawxEpoch", "UbxDriver", "resolve_tow",
           "week_off"]
