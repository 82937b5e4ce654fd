"""Carrier smoothing in the nav computer (seed V.D first step): with
``EstimatorConfig.use_carrier_smoothing`` the DGPS-corrected pseudoranges given to the estimator
carry a Hatch-smoothed value; a cycle slip the receiver flags (RXM-RAWX lock time restarting)
restarts that satellite's filter.  Reference: the same wires without code noise (the noise-free
corrected pseudorange of each satellite and epoch); the Hatch filter's noise reduction
(std ~ sigma / sqrt(k) for a noiseless carrier, Hatch 1982)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nav_computer.core import NavComputer
from nav_computer.output import TangentPlane
from nav_computer.tuning import default_params
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario

DURATION_S = 60.0
IMU_HZ = 40.0


def _run(tmp_path, name, smoothing, **sim_kw):
    sc = scenario()
    sim = WireSim(sc, carrier=True, **sim_kw)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    _, est = default_params(sc)
    nc = NavComputer(sc, "fake", tmp_path / name, estimator=fe,
                     est_config=replace(est, use_carrier_smoothing=smoothing))
    feed(nc, sim.wires(DURATION_S, imu_rate_hz=IMU_HZ))
    nc.finish()
    nc.close()
    by = {(round(e.t_s - sim.t0), s.prn): s for e in fe.epochs for s in e.sats}
    return sim, nc, by


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    _, _, by = _run(tmp_path_factory.mktemp("ref"), "ref", False)
    return {k: s.pseudorange_m for k, s in by.items()}


def test_smoothed_pseudoranges_are_less_noisy_than_raw(tmp_path, reference):
    # GIVEN rover code noise of 1 m (seeded), a noiseless carrier, DGPS corrections
    _, nc, by = _run(tmp_path, "noisy", True, code_noise_m=1.0, noise_seed=5)
    # WHEN the epochs after 20 s of smoothing are compared with the noise-free pseudoranges
    keys = [k for k in by if k[0] >= 20 and k in reference]
    assert len(keys) > 200
    raw = np.array([by[k].pseudorange_m - reference[k] for k in keys])
    sm = np.array([by[k].smoothed_pseudorange_m - reference[k] for k in keys])
    # THEN the raw error is the code noise (DGPS keeps it: std ~1 m) and the smoothed one is
    # below a third of it (1/sqrt(k) with k >= 20 epochs: <= 0.22); no bias from the moving
    # DGPS corrections (the carrier is corrected like the code)
    assert 0.8 < np.std(raw) < 1.2
    assert np.std(sm) < np.std(raw) / 3.0
    assert abs(np.mean(sm)) < 0.1
    assert nc.fusion["epochs_carrier_smoothed"] == nc.fusion["gnss_epochs_fused"] > 50


def test_flagged_cycle_slip_restarts_that_satellite(tmp_path, reference):
    # GIVEN a 777-cycle slip (148 m) of one satellite at 40 s, the lock time restarting
    sc = scenario()
    probe = WireSim(sc)
    prn = probe.visible(probe.t0 + 40.0, probe.pos_ecef(probe.t0 + 40.0))[0].prn
    _, nc, by = _run(tmp_path, "slip", True, code_noise_m=1.0, noise_seed=5,
                     slips=[(prn, probe.t0 + 40.0, 777)])
    # THEN at 40 s that satellite's filter restarted (smoothed == its raw pseudorange) ...
    assert by[(40, prn)].smoothed_pseudorange_m == by[(40, prn)].pseudorange_m
    assert nc.fusion["hatch_resets_slip"] == 1
    # ... the others kept smoothing, and afterwards it converges again without a 148 m step
    other = next(p for (t, p) in by if t == 40 and p != prn)
    assert by[(40, other)].smoothed_pseudorange_m != by[(40, other)].pseudorange_m
    after = [by[(t, prn)].smoothed_pseudorange_m - reference[(t, prn)] for t in range(45, 60)
             if (t, prn) in by and (t, prn) in reference]
    assert len(after) >= 10 and max(abs(x) for x in after) < 1.5
