"""Rover receiver driver: the UBX byte stream -> time-tagged messages through the shared codec
(``archytas.contracts.ubx.UbxDecoder``: Fletcher-8, lengths, message definitions).

Time tags (GPS seconds): RXM-RAWX = ``week * 604800 + rcvTow`` (its measurement time, on the
receiver's clock); NAV-PVT / NAV-SAT / NAV-CLOCK = their iTOW, the week taken as the one that puts
it nearest the previous tag of this wire; AID-HUI (no time of its own) takes the tag of the next
timed message (``nav_computer.drivers.stream``).  The first reference is the scenario start.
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

    def _tag(self, m) -> float | None:
        if isinstance(m, RawxEpoch):
            return m.week * SECONDS_PER_WEEK + m.rcv_tow_s
        if isinstance(m, (NavPvt, NavSat, NavClock)):
            return max(resolve_tow(m.itow_ms / 1000.0, self._ref_s), self._ref_s)
        return None  # IonoUtc and anything untimed: the next timed message's tag


__all__ = ["IonoUtc", "NavClock", "NavPvt", "NavSat", "RawxEpoch", "UbxDriver", "resolve_tow"]
