"""Estimators of the navigation computer, selectable by name, same inputs and outputs
(``nav_computer.types.Estimator``).  Split like PX4 EKF2: predict, per-sensor control, fuse, checks.

    est = make_estimator("ekf", EstimatorConfig(), lat0_rad, lon0_rad, alt0_m)
    est.predict(imu_sample)              # every IMU sample, at the fusion horizon
    records = est.fuse_gnss(gnss_epoch)  # epoch.t_s == time of the last predict()
    sol = est.solution()                 # NavSolution at the fusion horizon

- ``complementary``: the seed's design (chapter IV, Appendix A), see ``complementary.py``.
- ``ekf``: the seed's future work V.A-V.C (discrete, extended, tightly coupled), see ``ekf.py``.
- ``rtk``: the EKF plus double-differenced carrier phase and integer ambiguities (seed V.D in
  full), see ``rtk/estimator.py``.
"""

from __future__ import annotations

from nav_computer.estimators.config import SEED_RV_DIAG, SEED_RW_DIAG, EstimatorConfig
from nav_computer.estimators.hatch import HatchBank, HatchFilter
from nav_computer.types import Estimator

ESTIMATOR_NAMES: tuple[str, ...] = ("complementary", "ekf", "rtk")


def make_estimator(
    name: str,
    config: EstimatorConfig,
    origin_lat_rad: float,
    origin_lon_rad: float,
    origin_alt_m: float,
) -> Estimator:
    """The estimator called ``name`` ("complementary" or "ekf"), ENU tangent plane at the origin."""
    if name == "complementary":
        from nav_computer.estimators.complementary import ComplementaryEstimator

        return ComplementaryEstimator(config, origin_lat_rad, origin_lon_rad, origin_alt_m)
    if name == "ekf":
        from nav_computer.estimators.ekf import EkfEstimator

        return EkfEstimator(config, origin_lat_rad, origin_lon_rad, origin_alt_m)
    if name == "rtk":
        from nav_computer.estimators.rtk.estimator import RtkEstimator

        return RtkEstimator(config, origin_lat_rad, origin_lon_rad, origin_alt_m)
    raise ValueError(f"unknown estimator {name!r}; choose one of {ESTIMATOR_NAMES}")


__all__ = [
    "ESTIMATOR_NAMES",
    "SEED_RV_DIAG",
    "SEED_RW_DIAG",
    "EstimatorConfig",
    "HatchBank",
    "HatchFilter",
    "make_estimator",
]
