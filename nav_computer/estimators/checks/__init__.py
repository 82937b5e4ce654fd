"""Integrity checks, in their own place (PX4 EKF2's GnssChecks habit), used by both estimators
through ``estimators.gnss_control`` (the one integrity stage) and by the node:

- ``raim``: innovation gate, RAIM fault detection and exclusion, satellite exclusion bookkeeping;
- ``consistency``: GNSS vs INS (clock jump, position disagreement, solution separation, trend),
  the filter's NIS, the GNSS timeout;
- ``stuck``: frozen GNSS data;
- ``imu``: IMU plausibility (held sensors, spikes, saturation, vibration).
"""

from nav_computer.estimators.checks.consistency import (
    CoastMonitor,
    ConsistencyMonitor,
    PositionConsistency,
    TrendMonitor,
    position_consistency,
    solution_separation,
)
from nav_computer.estimators.checks.raim import (
    ExclusionList,
    RaimResult,
    chi2_threshold,
    raim_fde,
    test_ratio,
)
from nav_computer.estimators.checks.stuck import StuckDetector

__all__ = [
    "CoastMonitor",
    "ConsistencyMonitor",
    "ExclusionList",
    "PositionConsistency",
    "RaimResult",
    "StuckDetector",
    "TrendMonitor",
    "chi2_threshold",
    "position_consistency",
    "raim_fde",
    "solution_separation",
    "test_ratio",
]
