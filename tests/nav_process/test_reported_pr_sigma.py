"""The receiver's code sigma from RXM-RAWX prStdev, de-quantized (nav_computer.dgps.sigma
ReportedPrSigma).  prStdev is 0.01 m * 2^n (u-blox M8 interface description); the receiver
emulator reports the level nearest its estimate on a log scale (emulators/gps_receiver/node.py).
References: the mean of the reported variances (computed here), and a seeded dithering estimate
whose true sigma is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_computer.dgps.sigma import PRSTD_WINDOW_EPOCHS, ReportedPrSigma, pr_sigma_from_std_idx


def _level(sigma_m: float) -> int:
    """The emulator's rule: nearest level on a log scale."""
    return int(min(15, max(0, round(math.log2(sigma_m / 0.01)))))


def test_a_single_epoch_flip_to_the_next_level_moves_sigma_by_the_mean_not_x2():
    """GIVEN a satellite reported at 0.16 m (n = 4) for 10 epochs, then once at 0.32 m (n = 5)
    (seen on the approach: the zenith satellite G15, the snapshot VPL 7.3 -> 10.3 m for that
    epoch) THEN that epoch's sigma is the root of the mean of the 10 latest reported variances
    (0.177 m), not 0.32 m; and the next epoch at 0.16 m is again that mean."""
    r = ReportedPrSigma()
    for k in range(10):
        assert r.sigma_m(float(k), [15], [4])[0] == pytest.approx(0.16)
    s = r.sigma_m(10.0, [15], [5])[0]
    ref = math.sqrt((9 * 0.16**2 + 0.32**2) / 10)
    assert s == pytest.approx(ref, rel=1e-12) and s < 0.2
    assert r.sigma_m(11.0, [15], [4])[0] == pytest.approx(ref, rel=1e-12)
    assert r.rises == 0


def test_a_dithering_estimate_is_resolved_below_one_level():
    """GIVEN a receiver estimate of true sigma 0.22 m (between the levels 0.16 and 0.32 m) with
    the epoch-to-epoch scatter of a C/N0 estimate (log-normal, 15 % sd; seeded) THEN the raw
    reports are only ever 0.16 or 0.32 m (off by -27 / +45 %, a x4 variance step between
    epochs), while the de-quantized sigma averages within 15 % of 0.22 m (measured +10 %: the
    mean of variances leans high, the conservative side) and its variance moves by at most
    1 / window of one step from an epoch to the next."""
    rng = np.random.default_rng(3)
    r = ReportedPrSigma()
    true = 0.22
    out, raw = [], []
    for k in range(300):
        est = true * math.exp(rng.normal(0.0, 0.15))
        n = _level(est)
        raw.append(pr_sigma_from_std_idx(n))
        out.append(r.sigma_m(float(k), [9], [n])[0])
    assert set(np.round(raw, 2)) == {0.16, 0.32}
    settled = np.array(out[PRSTD_WINDOW_EPOCHS:])
    assert abs(float(np.mean(settled)) / true - 1.0) < 0.15
    step = 0.32**2 - 0.16**2
    assert float(np.max(np.abs(np.diff(settled**2)))) <= step / PRSTD_WINDOW_EPOCHS + 1e-12


def test_a_real_rise_is_taken_at_once_and_a_new_lock_starts_afresh():
    """GIVEN 0.16 m for 10 epochs, THEN a report two levels up (0.64 m: jamming, a C/N0 drop of
    ~12 dB) is used at once (never averaged away); a gap longer than 3 s (lost lock) starts the
    average again from the first new report."""
    r = ReportedPrSigma()
    for k in range(10):
        r.sigma_m(float(k), [7], [4])
    assert r.sigma_m(10.0, [7], [6])[0] == pytest.approx(0.64)
    assert r.rises == 1
    # the fall back is taken over the window (conservative): above 0.16 m for a while
    assert r.sigma_m(11.0, [7], [4])[0] > 0.4
    # lost for 5 s, back at 0.16 m: the old history is gone
    assert r.sigma_m(17.0, [7], [4])[0] == pytest.approx(0.16)


def test_satellites_are_independent_and_a_repeated_epoch_replaces_its_report():
    r = ReportedPrSigma()
    a = r.sigma_m(0.0, [3, 5], [4, 7])
    assert a == pytest.approx([0.16, 1.28])
    b = r.sigma_m(0.0, [3, 5], [5, 7])  # the same epoch again: its report replaced
    assert b == pytest.approx([0.32, 1.28])


def test_a_bad_window_is_refused():
    with pytest.raises(ValueError, match="window"):
        ReportedPrSigma(window=0)


def test_the_datasheet_code_noise_is_a_floor_under_the_wire():
    """GIVEN the thesis receiver (the seed's receiver noise 1.5 m, its datasheet figure; the
    nearest prStdev level is 1.28 m, n = 7) THEN the sigma used is 1.5 m, not the level; a
    report above the floor (2.56 m, n = 8) is used as reported; the half-doublet's nav computer
    is configured so (nav_computer.tuning), the modern approach's is not (its prStdev is the
    receiver's own per-measurement estimate)."""
    from archytas.scenario import load_scenario
    from nav_computer.tuning import default_params

    r = ReportedPrSigma(floor_m=1.5)
    assert r.sigma_m(0.0, [4], [7])[0] == pytest.approx(1.5)
    assert r.sigma_m(0.0, [5], [8])[0] == pytest.approx(2.56)
    assert default_params(load_scenario("half-doublet"))[0].rx_code_sigma_m == pytest.approx(1.5)
    assert default_params(load_scenario("approach"))[0].rx_code_sigma_m == 0.0
    with pytest.raises(ValueError, match="floor"):
        ReportedPrSigma(floor_m=-1.0)
