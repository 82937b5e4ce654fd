"""The navigation mode machine and the event log (STATUSTEXT, the report, the bus log).

Modes (HEARTBEAT custom_mode, a STATUSTEXT on every change): init -> dgps | standalone, coasting
(the estimator's solution flags); a frozen GNSS stream (``checks.StuckDetector``) coasts too.
Satellites excluded and readmitted (the solution's ``sats_excluded``) and the estimator's
integrity flags (``estimators.gnss_control``) each give one text per transition.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

from nav_computer.types import NavSolution

# MAV_SEVERITY
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6

# estimator integrity flags (nav_computer.estimators.gnss_control) -> STATUSTEXT (on, off, severity)
INTEGRITY_TEXTS = {
    "clock_reset": ("GNSS clock jump: clock state reset", "", SEVERITY_NOTICE),
    "gnss_inconsistent": ("GNSS/INS inconsistent: GNSS not fused", "GNSS/INS consistent again",
                          SEVERITY_WARNING),
    "gnss_reset": ("GNSS/INS disagree: position reset to GNSS", "", SEVERITY_WARNING),
    # the mean NIS over the consistency window above its chi-square bound: the reported
    # covariance is scaled by it (estimators/ekf/estimator.py): a tuning NOTICE, not an alarm
    # (with Doppler fusion the pseudorange NIS of DGPS residuals runs ~1.3 at times)
    "inconsistent": ("navigation NIS high: covariance scaled", "navigation NIS nominal",
                     SEVERITY_NOTICE),
    "spoof_suspected": ("GNSS spoofing suspected: INS disagrees", "GNSS spoofing alarm cleared",
                        SEVERITY_WARNING),
    # Doppler velocity and INS disagree more each epoch: the INS is wrong (a bias step), its
    # covariance inflated, GNSS kept fused and no satellite blamed (estimators/gnss_control.py)
    "ins_error": ("INS error: covariance inflated", "INS error cleared", SEVERITY_WARNING),
}

_MODE_TEXTS = {
    "coasting": "GNSS lost: coasting on INS",
    "init": "navigation initialising",
}


class EventLog:
    """Every event of the run: kept for the report, sent as STATUSTEXT (``statustext`` once a
    MAVLink output exists) and to ``sink`` (the bus log)."""

    def __init__(self, start_gps_s: float, sink: Callable[[dict], None] | None = None) -> None:
        self.start_gps_s = start_gps_s
        self.sink = sink
        self.statustext: Callable[[int, str], None] | None = None
        self.events: list[dict[str, Any]] = []

    def emit(self, t_s: float, kind: str, text: str, severity: int) -> None:
        ev = {"gps_s": round(t_s, 6), "sim_t_s": round(t_s - self.start_gps_s, 6), "kind": kind,
              "text": text, "severity": severity}
        self.events.append(ev)
        if self.statustext is not None:
            self.statustext(severity, text)
        if self.sink is not None:
            self.sink(ev)


class ModeMachine:
    """The navigation mode from the solution's flags; events on every change."""

    def __init__(self, log: EventLog) -> None:
        self.log = log
        self.mode = "init"
        self.excluded: set[int] = set()
        self.exclusions: Counter[str] = Counter()  # exclusions per satellite ("G07")
        self._integrity_flags: frozenset[str] = frozenset()

    def update(self, sol: NavSolution, gnss_stuck: bool, clock_jump_m: float) -> None:
        """``gnss_stuck``: the GNSS data are frozen (not fused: the INS coasts);
        ``clock_jump_m``: the size of the newest receiver clock jump (for its text)."""
        f = sol.flags
        if "initialising" in f:
            mode = "init"
        elif "coasting" in f:
            mode = "coasting"
        elif "dgps" in f:
            mode = "dgps"
        elif "standalone" in f:
            mode = "standalone"
        else:
            mode = self.mode if self.mode != "init" else "standalone"
        if gnss_stuck and mode in ("dgps", "standalone"):
            mode = "coasting"
        emit = self.log.emit
        if mode != self.mode:
            old, self.mode = self.mode, mode
            if mode == "dgps":
                text = "DGPS regained" if old in ("standalone", "coasting") else "DGPS fix"
            elif mode == "standalone":
                text = "DGPS lost: standalone GPS" if old == "dgps" else "standalone GPS fix"
            else:
                text = _MODE_TEXTS[mode]
            if old == "coasting" and mode != "coasting":
                text = f"GNSS regained ({mode})"
            sev = SEVERITY_WARNING if mode in ("coasting", "standalone") else SEVERITY_NOTICE
            emit(sol.t_s, f"mode:{old}->{mode}", text, sev)
        ex = set(sol.sats_excluded)
        for prn in sorted(ex - self.excluded):
            self.exclusions[f"G{prn:02d}"] += 1
            emit(sol.t_s, "sat_excluded", f"satellite G{prn:02d} excluded", SEVERITY_WARNING)
        for prn in sorted(self.excluded - ex):
            emit(sol.t_s, "sat_readmitted", f"satellite G{prn:02d} readmitted", SEVERITY_NOTICE)
        self.excluded = ex
        prev = self._integrity_flags
        now = frozenset(x for x in f if x in INTEGRITY_TEXTS)
        if now == prev:
            return
        self._integrity_flags = now
        for name in sorted(now ^ prev):
            on, off, sev = INTEGRITY_TEXTS[name]
            if name in now:
                text = on
                if name == "clock_reset":
                    text = f"GNSS clock jump {clock_jump_m:.0f} m: clock state reset"
                emit(sol.t_s, f"integrity:{name}:on", text, sev)
            elif off:
                emit(sol.t_s, f"integrity:{name}:off", off, SEVERITY_NOTICE)
