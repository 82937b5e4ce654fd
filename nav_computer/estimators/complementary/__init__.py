"""``complementary``: the seed's design (chapter IV, Appendix A): ``design`` (eq. 4.1-4.9, the
steady-state gains), ``estimator`` (the filter at the IMU and GNSS rates)."""

from nav_computer.estimators.complementary.estimator import ComplementaryEstimator, open_loop_phi_qd

__all__ = ["ComplementaryEstimator", "open_loop_phi_qd"]
