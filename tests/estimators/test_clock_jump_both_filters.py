"""A receiver clock jump (a u-blox receiver that steps its clock by 1 ms when clock steering is off:
300 km on every pseudorange at once) is the same wire behaviour for any filter, so both
estimators run the same check (``GnssControl.clock_jump``) and reset their clock state.
Reference: the run without the jump -- the same seed, so after the reset the errors must be what
they are without it (the jump is removed exactly, up to the fix's clock noise)."""

import numpy as np
import pytest

from nav_computer.estimators import EstimatorConfig, make_estimator
from tests.helpers.estsim import ORIGIN, SimConfig, run_estimator, simulate

ONE_MS_M = 299_792.458


@pytest.mark.parametrize("name", ["complementary", "ekf"])
def test_a_one_ms_clock_jump_is_reset_not_coasted_through(name):
    runs = {}
    for jump in (None, (30.0, ONE_MS_M)):
        run = simulate(SimConfig(seed=4, duration_s=60, imu_rate_hz=100, clock_jump=jump))
        est = make_estimator(name, EstimatorConfig(), *ORIGIN)
        runs[jump is not None] = (run_estimator(est, run, every=10), est)
    (clean, _), (jumped, est) = runs[False], runs[True]
    after = jumped.t_rel_s > 31.0
    # THEN the estimator flagged one clock reset and never coasted after it
    assert any("clock_reset" in f for f in jumped.flags)
    assert not any("coasting" in f for f, a in zip(jumped.flags, after, strict=True) if a)
    # AND its position error after the jump returns to the clean run's: the reset takes the
    # snapshot fix's clock (1-sigma ~0.4 m with 8 satellites of 0.5 m), a transient the filter
    # then removes -- measured at most 0.93 m (complementary) / 0.03 m (EKF) on this seed,
    # bounded here by 1.5 m; 30 s later within 1 cm (measured 4e-8 m / 1.4e-3 m)
    err = np.linalg.norm(jumped.err_enu_m[after] - clean.err_enu_m[after], axis=1)
    assert float(err.max()) < 1.5
    assert float(err[-1]) < 0.01


@pytest.mark.parametrize("name", ["complementary", "ekf"])
def test_an_announced_clock_jump_is_reset_without_a_flag(name):
    """GIVEN the same 1 ms jump, its epoch carrying the receiver's clkReset (RXM-RAWX recStat bit
    1: u-blox announces its own ms clock steering) THEN the clock state is reset as for an
    unannounced jump (same error bounds, against the run without a jump) but no "clock_reset"
    flag is raised -- the receiver said so, it is no fault -- and it is counted as announced."""
    clean = run_estimator(make_estimator(name, EstimatorConfig(), *ORIGIN),
                          simulate(SimConfig(seed=4, duration_s=60, imu_rate_hz=100)), every=10)
    run = simulate(SimConfig(seed=4, duration_s=60, imu_rate_hz=100,
                             clock_jump=(30.0, ONE_MS_M), clock_jump_announced=True))
    assert sum(e.clock_reset for e in run.gnss.values()) == 1
    est = make_estimator(name, EstimatorConfig(), *ORIGIN)
    jumped = run_estimator(est, run, every=10)
    after = jumped.t_rel_s > 31.0
    assert not any("clock_reset" in f for f in jumped.flags)
    assert not any("coasting" in f for f, a in zip(jumped.flags, after, strict=True) if a)
    assert est.report_extra()["clock_resets"] == {"unannounced": 0, "announced": 1,
                                                  "correction_mode_change": 0}
    err = np.linalg.norm(jumped.err_enu_m[after] - clean.err_enu_m[after], axis=1)
    assert float(err.max()) < 1.5
    assert float(err[-1]) < 0.01
