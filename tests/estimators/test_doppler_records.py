"""Every Doppler velocity fix the EKF is offered fills innovation records, as the pseudoranges do
(PX4 EKF2's habit: every aid source fills the same record).  References: the record's definition
(``nav_computer.types.InnovationRecord``; innovation = z - h(x) with h(x) = the INS antenna
velocity, innovation variance S = P_vv + R of a 3-vector update, test ratio nu^2 / (gate^2 S) per
axis), and the simulator's truth (the range rates are built from the true velocity)."""

import numpy as np

from nav_computer.estimators import EstimatorConfig, make_estimator
from tests.helpers.estsim import ORIGIN, SimConfig, run_estimator, simulate


def _records(**cfg):
    run = simulate(SimConfig(seed=3, duration_s=30, imu_rate_hz=100, doppler_sigma_mps=0.05,
                             **cfg))
    est = make_estimator("ekf", EstimatorConfig(), *ORIGIN)
    res = run_estimator(est, run, every=10)
    return run, res.records


def test_each_epoch_gives_three_doppler_records_with_consistent_figures():
    # GIVEN a 30 s run with a Doppler (0.05 m/s) on every satellite
    run, recs = _records()
    dop = [r for r in recs if r.source.startswith("dop:")]
    pr_epochs = sorted({r.t_s for r in recs if r.source.startswith("pr:")})
    # THEN every fused epoch has vE, vN, vU records (the first epochs initialise: no records)
    by_t: dict[float, list] = {}
    for r in dop:
        by_t.setdefault(r.t_s, []).append(r)
    assert sorted(by_t) == pr_epochs and len(pr_epochs) >= 25
    for rs in by_t.values():
        assert [r.source for r in rs] == ["dop:vE", "dop:vN", "dop:vU"]
    fused = [r for r in dop if r.fused]
    # after convergence nearly all are fused (a 5-sigma gate on a consistent filter)
    assert len(fused) >= 0.9 * len(dop)
    for r in fused:
        # S = P_vv + R >= R, and the test ratio is the record's own nu^2 / (gate^2 S)
        assert r.innovation_variance >= r.observation_variance > 0.0
        assert np.isclose(r.test_ratio, r.innovation**2 / (25.0 * r.innovation_variance))
    # AND the observation is the true antenna velocity to the fix's noise: 0.05 m/s per range
    # rate through a DOP of ~2 -> within 0.5 m/s (5 sigma of 0.1)
    t_rel = run.t_rel_s
    for r in fused:
        k = int(np.argmin(np.abs(t_rel - (r.t_s - (run.imu[0].t_s)))))
        axis = ("dop:vE", "dop:vN", "dop:vU").index(r.source)
        assert abs(r.observation - run.vel_enu_mps[k, axis]) < 0.5
    # AND the innovations are consistent: their normalised square averages ~1 (chi-square of
    # n dof: mean 1 +- 3 sqrt(2/n))
    nis = np.array([r.innovation**2 / r.innovation_variance for r in fused[6:]])
    assert abs(nis.mean() - 1.0) < 3.0 * np.sqrt(2.0 / nis.size)


def test_no_doppler_no_records():
    # GIVEN range rates nowhere (no Doppler in the epochs) THEN only pseudorange records
    run = simulate(SimConfig(seed=3, duration_s=10, imu_rate_hz=100))
    est = make_estimator("ekf", EstimatorConfig(), *ORIGIN)
    recs = run_estimator(est, run, every=10).records
    assert recs and all(r.source.startswith("pr:") for r in recs)
