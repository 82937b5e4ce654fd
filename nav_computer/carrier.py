"""Cycle-slip evidence of the receiver itself (RXM-RAWX), for the carrier-smoothing filters:
carrier not valid, lock time lower than at the previous epoch (the receiver restarted its lock
counter), or a change of the half-cycle flags (half a cycle added to or removed from the phase)
(u-blox M8 interface description, RXM-RAWX locktime / trkStat).  The Hatch filter's own
code-minus-carrier jump test (``HatchFilter.slip_threshold_m``) catches what the receiver did
not flag."""

from __future__ import annotations

from archytas.contracts.ubx import RawxEpoch


class ReceiverSlips:
    def __init__(self) -> None:
        self._lock: dict[int, tuple[int, bool, bool]] = {}  # PRN -> (locktime, halfCyc, subHalfCyc)

    def slipped(self, rawx: RawxEpoch) -> list[int]:
        """The GPS PRNs of this epoch whose carrier slipped by the receiver's own flags."""
        out = []
        lock = self._lock
        for m in rawx.meas:
            if m.gnss_id != 0:
                continue
            prev = lock.get(m.sv_id)
            now = (m.locktime_ms, m.half_cyc, m.sub_half_cyc)
            lock[m.sv_id] = now
            if (not m.cp_valid) or (prev is not None and (
                    now[0] < prev[0] or now[1] != prev[1] or now[2] != prev[2])):
                out.append(m.sv_id)
        return out
