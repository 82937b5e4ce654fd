"""Irregular and tiny prediction steps, as the nav computer makes them: when a GNSS epoch falls
between two IMU samples the state is predicted to the epoch with the next sample's rates (zero-
order hold) and then on to the sample (``ImuPropagation.predict_to``).  Reference: the same
run predicted in whole steps -- splitting a step changes the integration only by the held rates
over the part (second order in the step), so the solutions agree to millimetres."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nav_computer.estimators import EstimatorConfig, make_estimator
from tests.helpers.estsim import ORIGIN, SimConfig, simulate


def _run(name, run, fractions):
    est = make_estimator(name, EstimatorConfig(), *ORIGIN)
    sols = []
    for k, imu in enumerate(run.imu):
        f = fractions.get(k)
        if f is not None:  # split: part to t - (1 - f) dt with this sample's values, then the rest
            part = replace(imu, t_s=imu.t_s - (1.0 - f) * imu.dt_s, dt_s=f * imu.dt_s)
            est.predict(part)
            est.predict(replace(imu, dt_s=(1.0 - f) * imu.dt_s))
            est.predict(replace(imu, dt_s=0.0))  # a zero step (same time again) changes nothing
        else:
            est.predict(imu)
        ep = run.gnss.get(k)
        if ep is not None:
            est.fuse_gnss(ep)
        if k % 50 == 0:
            sols.append(est.solution())
    return sols


@pytest.mark.parametrize("name", ["ekf", "complementary"])
def test_split_and_tiny_steps_match_whole_steps(name):
    # GIVEN 40 s of the seeded S-turn at 100 Hz, and the same with one step in 25 split at
    # fractions from 1e-6 to 0.999999 of the 10 ms interval (1 ns .. 10 ms parts)
    run = simulate(SimConfig(seed=4, duration_s=40.0, imu_rate_hz=100.0))
    rng = np.random.default_rng(4)
    choices = [1e-6, 1e-3, 0.3, 0.5, 0.9, 0.999999]
    fractions = {k: choices[int(rng.integers(len(choices)))] for k in range(5, len(run.imu), 25)}
    whole = _run(name, run, {})
    split = _run(name, run, fractions)
    # THEN every output agrees: position to 2 cm, velocity to 5 mm/s, attitude to 1e-4 rad,
    # the covariance to 1 %, and nothing is NaN (the EKF's trapezoid rule becomes a held rate
    # over the split part: ~1e-5 m/s per split, 160 splits here; the complementary filter's ZOH
    # of eq. 4.3 is exact for held inputs: it agrees to ~1e-5 m)
    for a, b in zip(whole, split, strict=False):
        assert np.all(np.isfinite(b.pos_ecef_m)) and np.all(np.isfinite(b.pos_cov_enu_m2))
        assert np.max(np.abs(a.pos_ecef_m - b.pos_ecef_m)) < 2e-2
        assert np.max(np.abs(a.vel_ecef_mps - b.vel_ecef_mps)) < 5e-3
        assert abs(a.roll_rad - b.roll_rad) < 1e-4 and abs(a.pitch_rad - b.pitch_rad) < 1e-4
        assert np.allclose(np.diag(a.pos_cov_enu_m2), np.diag(b.pos_cov_enu_m2), rtol=1e-2)
        assert a.flags == b.flags
