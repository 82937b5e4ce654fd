"""Doppler velocity fix and the INS-error judgement (gnss_control.GnssControl.doppler).

References: the range-rate model rate_i = e_i . (v_sat,i - v_rx) + drift (geometry.doppler_velocity,
an independent least-squares inversion of synthetic range rates built here from that model), and
the step-vs-ramp rule of GnssControl.doppler's docstring (an accelerometer bias b makes the INS
velocity error grow by b T per epoch; a spoofer's velocity offset is a step)."""

from dataclasses import replace

import numpy as np
import pytest

from archytas.frames import TangentPlane
from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.geometry import EpochSats, doppler_fix
from nav_computer.estimators.gnss_control import (
    DOPPLER_MAX_VARIANCE_FACTOR,
    DOPPLER_POOL_EPOCHS,
    GnssControl,
)


def _sats(v_rx, drift=3.0, ramp_prn=None, ramp_mps=0.0, seed=7):
    rng = np.random.default_rng(seed)
    az = np.radians([10, 70, 130, 190, 250, 310, 40, 280])
    el = np.radians([60, 35, 20, 50, 25, 70, 15, 40])
    los = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    pos = los * 2.2e7
    vel = rng.normal(0.0, 800.0, (8, 3))
    rr = np.einsum("ij,ij->i", los, vel - v_rx) + drift + rng.normal(0.0, 0.01, 8)
    prns = tuple(range(1, 9))
    if ramp_prn is not None:
        rr[prns.index(ramp_prn)] += ramp_mps
    return EpochSats(prns, pos, vel, np.zeros(8), np.ones(8), rr)


def test_doppler_fix_recovers_velocity_and_excludes_one_bad_rate():
    v = np.array([30.0, -12.0, -1.5])
    fix = doppler_fix(_sats(v), np.zeros(3), 0.05, 1e-4)
    # 0.01 m/s range-rate noise, PDOP ~2: the fix within 0.05 m/s (5 sigma)
    assert np.allclose(fix.vel_enu_mps, v, atol=0.05) and fix.excluded == ()
    bad = doppler_fix(_sats(v, ramp_prn=4, ramp_mps=1.0), np.zeros(3), 0.05, 1e-4)
    assert bad.excluded == (4,) and np.allclose(bad.vel_enu_mps, v, atol=0.05)


def test_ramp_is_an_ins_error_and_a_step_is_not():
    cfg = EstimatorConfig()
    v = np.array([30.0, 0.0, 0.0])
    p_vv = np.eye(3) * 0.01**2
    for kind, offsets in (("ramp", [0.0, 0.5, 1.0]), ("step", [0.0, 0.5, 0.5])):
        ctl = GnssControl(cfg, TangentPlane(0.6, -2.1, 40.0))
        verdicts = []
        for k, off in enumerate(offsets):
            # the INS velocity is off by `off` m/s east (ramp: a 0.5 m/s^2 bias, 1 Hz epochs;
            # step: the GNSS velocity offset of a spoofer's onset)
            chk = ctl.doppler(float(k), _sats(v, seed=k), np.zeros(3), v - [off, 0, 0], p_vv)
            dv, ins = chk.innovation_mps, chk.ins_error
            verdicts.append((dv is not None, ins))
        assert verdicts[0] == (True, False)  # consistent: fused
        assert verdicts[1] == (False, False)  # first disagreement: ambiguous, not fused
        if kind == "ramp":
            assert verdicts[2] == (True, True) and "ins_error" in ctl.flags(2.0, True)
        else:
            assert verdicts[2] == (False, False) and ctl.ins_errors == 0


def test_a_growth_no_ins_can_make_is_not_an_ins_error():
    """A disagreement that grows by 8 m/s in one 1 s epoch (SA's dither at its onset, run G
    t = 45 s) is beyond INS_ERROR_MAX_ACCEL_MPS2 x T + the gate on its noise: not an INS error,
    not fused; the same growth at 0.5 m/s per epoch (the catalogue's bias step) is one."""
    cfg = EstimatorConfig()
    v = np.array([30.0, 0.0, 0.0])
    p_vv = np.eye(3) * 0.01**2
    for offsets, want in (([0.0, 0.5, 8.5], False), ([0.0, 0.5, 1.0], True)):
        ctl = GnssControl(cfg, TangentPlane(0.6, -2.1, 40.0))
        for k, off in enumerate(offsets):
            chk = ctl.doppler(float(k), _sats(v, seed=k), np.zeros(3), v - [off, 0, 0], p_vv)
        assert chk.ins_error is want and (chk.innovation_mps is not None) is want


def _noisy_sats(v_rx, sigma_mps, seed):
    s = _sats(v_rx, seed=seed)
    rng = np.random.default_rng((seed, 99))
    return EpochSats(s.prns, s.pos_enu_m, s.vel_enu_mps, s.pr_m, s.sigma_m,
                     s.range_rate_mps + rng.normal(0.0, sigma_mps, 8))


@pytest.mark.parametrize("sigma_mps, want_share", [(0.5, (0.0, 0.0)), (0.05, (0.95, 1.0))])
def test_doppler_noisier_than_modelled_is_refused_on_the_pooled_factor(sigma_mps, want_share):
    """GIVEN range rates with white noise of `sigma_mps` (0.5 m/s: SA's dither; 0.05 m/s: the
    model, doppler_sigma_mps) over 200 epochs; WHEN each epoch's Doppler fix is judged; THEN
    with SA no fix is used once the pool has filled (DOPPLER_POOL_EPOCHS), although single
    epochs pass the per-epoch factor <= 3 by chance (chi-square(3)/3 x 100 <= 3: ~2 % of them),
    and at the model's noise >= 95 % are used (per-epoch gate chi-square(3) at the RAIM P_fa;
    the pooled factor ~1), each with a covariance scaled by max(epoch, pooled) factor."""
    cfg = EstimatorConfig()
    v = np.array([30.0, 0.0, 0.0])
    ctl = GnssControl(replace(cfg, doppler_sigma_mps=0.05), TangentPlane(0.6, -2.1, 40.0))
    used, chance = 0, 0
    n = 200
    for k in range(n):
        sats = _noisy_sats(v, sigma_mps, seed=k)
        single = doppler_fix(sats, np.zeros(3), 0.05, cfg.raim_p_false_alarm)
        chk = ctl.doppler(float(k), sats, np.zeros(3), v, np.eye(3) * 0.01**2)
        if k < DOPPLER_POOL_EPOCHS:
            continue
        used += chk.fix is not None
        chance += single is not None and single.variance_factor <= DOPPLER_MAX_VARIANCE_FACTOR
        if chk.fix is not None:
            assert chk.fix.variance_factor >= 1.0
    share = used / (n - DOPPLER_POOL_EPOCHS)
    assert want_share[0] <= share <= want_share[1], share
    if sigma_mps > 0.1:
        assert chance >= 1  # the per-epoch gate alone lets some through (the defect fixed)
