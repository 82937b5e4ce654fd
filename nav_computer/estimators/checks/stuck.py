"""Stuck data: every pseudorange bit-identical to the previous epoch while the time tag advances is
impossible for live tracking (the ranges change by the range rate); the epoch is frozen data and is
not fused."""

from __future__ import annotations


class StuckDetector:
    """Frozen GNSS data: every pseudorange of the epoch bit-identical to the previous epoch's
    (same satellites, >= 4) while the time tag advanced."""

    def __init__(self) -> None:
        self._last: tuple[float, dict[int, float]] | None = None
        self.stuck = False
        self.epochs_stuck = 0

    def offer(self, t_s: float, pr_by_prn: dict[int, float]) -> bool:
        last = self._last
        self._last = (t_s, dict(pr_by_prn))
        frozen = (last is not None and t_s > last[0] and len(pr_by_prn) >= 4
                  and pr_by_prn == last[1])
        self.stuck = frozen
        if frozen:
            self.epochs_stuck += 1
        return frozen
