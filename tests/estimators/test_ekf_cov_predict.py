"""The EKF covariance prediction (precomputed F and Qd polynomial) against a direct evaluation of
the formulas of nav_computer/estimators/ekf/predict.py's docstring (an independent transcription:
F built entry by entry, Phi = I + FT + (FT)^2/2, Qd of the integrated white noises)."""

from __future__ import annotations

import numpy as np
import pytest

from archytas.frames import C_MPS
from nav_computer.estimators import EstimatorConfig
from nav_computer.estimators.ekf.predict import (
    BA,
    BG,
    CLK,
    DRF,
    P_,
    TH,
    V_,
    CovariancePredictor,
    N,
    skew,
)


def _reference(cfg, wie, p, c, f, t):
    fm = np.zeros((N, N))
    fm[P_, V_] = np.eye(3)
    if cfg.use_accelerometers:
        fm[V_, TH] = -skew(f)
        fm[V_, BA] = -c
    fm[V_, V_] = -2.0 * skew(wie)
    fm[TH, TH] = -skew(wie)
    fm[TH, BG] = -c
    fm[CLK, DRF] = 1.0
    ft = fm * t
    phi = np.eye(N) + ft + 0.5 * ft @ ft
    qa = cfg.accel_noise_mps2_rthz**2 if cfg.use_accelerometers else 1.0
    qd = np.zeros((N, N))
    for k in range(3):
        qd[k, k] = qa * t**3 / 3
        qd[k, 3 + k] = qd[3 + k, k] = qa * t**2 / 2
        qd[3 + k, 3 + k] = qa * t
        qd[6 + k, 6 + k] = cfg.gyro_noise_radps_rthz**2 * t
        qd[9 + k, 9 + k] = cfg.accel_bias_rw_mps2_rths**2 * t
        qd[12 + k, 12 + k] = cfg.gyro_bias_rw_radps_rths**2 * t
    qcl, qdr = C_MPS**2 * cfg.clock_s1_s, C_MPS**2 * cfg.clock_s2_per_s
    qd[CLK, CLK] = qcl * t + qdr * t**3 / 3
    qd[CLK, DRF] = qd[DRF, CLK] = qdr * t**2 / 2
    qd[DRF, DRF] = qdr * t
    out = phi @ p @ phi.T + qd
    return 0.5 * (out + out.T)


@pytest.mark.parametrize("use_acc", [True, False])
def test_covariance_step_equals_the_direct_formulas(use_acc):
    rng = np.random.default_rng(11)
    cfg = EstimatorConfig(use_accelerometers=use_acc)
    wie = (0.0, 5.9e-5, 4.3e-5)
    cp = CovariancePredictor(cfg, wie)
    a = rng.normal(size=(N, N))
    p = a @ a.T + np.eye(N)
    c = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    fs = [tuple(rng.normal(0, 3, 3)) for _ in range(4)]
    for f in fs:  # 4 samples of 5 ms (irregular steps accumulate the same way)
        cp.accumulate(0.005, f)
    f_mean = np.mean(fs, axis=0)
    got = cp.step(p, c)
    ref = _reference(cfg, wie, p, c, f_mean, 0.02)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    assert cp.pending_s == 0.0 and cp.step(got, c) is got  # nothing accumulated: no-op
