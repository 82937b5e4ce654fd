"""``ekf``: the seed's future work V.A-V.C, split as PX4 EKF2 splits its estimator: ``predict``
(strapdown error-state covariance), ``fuse`` (one measurement model per file's section: the
pseudorange and the Doppler velocity), ``estimator`` (the state, GNSS control and resets)."""

from nav_computer.estimators.ekf.estimator import EkfEstimator

__all__ = ["EkfEstimator"]
