"""Navigation-error statistics: pure numpy/scipy, no files (tested on synthetic tracks).

Conventions: errors are estimate minus truth, in the local tangent plane (east, north, up) of
the scenario origin, metres; the seed's Table 4.2 calls the axes x, y, z (x = E, y = N, z = U).

Accuracy requirements and alert limits (signal-in-space, 95 %), ICAO Annex 10 Volume I,
Table 3.7.2.4-1 (GNSS performance requirements) for APV and CAT I; CAT II/III as the GBAS GAST D
figures the project brief quotes (lateral 6.9 m / vertical 2.0 m 95 % at the 200 ft decision
height; alert limits 17 m / 10 m, Annex 10 Vol I Attachment D, 7.5.x and RTCA DO-253D).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Requirement:
    name: str
    horizontal_95_m: float  # accuracy, 95 % (lateral for CAT II/III)
    vertical_95_m: float
    hal_m: float  # horizontal (lateral) alert limit
    val_m: float  # vertical alert limit
    source: str
    note: str = ""


REQUIREMENTS: tuple[Requirement, ...] = (
    Requirement("APV-I", 16.0, 20.0, 40.0, 50.0, "ICAO Annex 10 Vol I Table 3.7.2.4-1"),
    Requirement("CAT I", 16.0, 4.0, 40.0, 10.0, "ICAO Annex 10 Vol I Table 3.7.2.4-1",
                "vertical accuracy 6.0 m to 4.0 m and VAL 35 m to 10 m: the strict ends are used"),
    Requirement("CAT II/III", 6.9, 2.0, 17.0, 10.0,
                "GBAS GAST D (Annex 10 Vol I Att. D; RTCA DO-253D)",
                "lateral accuracy at the 200 ft decision height"),
)

THREE_NM_M = 3 * 1852.0


def position_errors_enu(nav_enu_m: np.ndarray, truth_enu_m: np.ndarray) -> np.ndarray:
    """Estimate minus truth, (N, 3)."""
    return np.asarray(nav_enu_m, float) - np.asarray(truth_enu_m, float)


def percentile_95(x: np.ndarray) -> float:
    """95th percentile (numpy's default linear interpolation between order statistics)."""
    x = np.asarray(x, float)
    return float(np.percentile(x, 95.0)) if x.size else float("nan")


def error_summary(err_enu_m: np.ndarray) -> dict:
    """Mean and sigma per axis (seed Table 4.2), RMS, horizontal and vertical 95 % and max."""
    e = np.asarray(err_enu_m, float)
    if e.size == 0:
        nan3 = [float("nan")] * 3
        return {"samples": 0, "position_error_enu_m": {"mean": nan3, "std": nan3},
                "rms_enu_m": nan3, "horizontal_95_m": float("nan"), "vertical_95_m": float("nan"),
                "horizontal_max_m": float("nan"), "vertical_max_m": float("nan")}
    h = np.hypot(e[:, 0], e[:, 1])
    v = np.abs(e[:, 2])
    return {
        "samples": len(e),
        # sigma is the sample standard deviation (ddof = 1)
        "position_error_enu_m": {"mean": e.mean(axis=0).tolist(),
                                 "std": e.std(axis=0, ddof=1 if len(e) > 1 else 0).tolist()},
        "rms_enu_m": np.sqrt((e**2).mean(axis=0)).tolist(),
        "horizontal_95_m": percentile_95(h),
        "vertical_95_m": percentile_95(v),
        "horizontal_max_m": float(h.max()),
        "vertical_max_m": float(v.max()),
    }


def requirement_check(h95_m: float, v95_m: float) -> dict:
    return {
        r.name: {
            "horizontal_95_m": r.horizontal_95_m,
            "vertical_95_m": r.vertical_95_m,
            "meets_horizontal": bool(h95_m <= r.horizontal_95_m),
            "meets_vertical": bool(v95_m <= r.vertical_95_m),
            "meets": bool(h95_m <= r.horizontal_95_m and v95_m <= r.vertical_95_m),
            "source": r.source,
        }
        for r in REQUIREMENTS
    }


def sample_durations_s(t_s: np.ndarray) -> np.ndarray:
    """Time each sample stands for (half the gap to each neighbour), so that irregular output
    rates weigh correctly in 'time under the alert limit'."""
    t = np.asarray(t_s, float)
    if t.size < 2:
        return np.zeros_like(t)
    d = np.diff(t)
    w = np.empty_like(t)
    w[0], w[-1] = d[0] / 2, d[-1] / 2
    w[1:-1] = (d[:-1] + d[1:]) / 2
    return w


def accuracy_within_alert_limits(t_s: np.ndarray, err_enu_m: np.ndarray) -> dict:
    """Accuracy, not integrity: time (s and fraction) the TRUE horizontal and vertical errors
    stay under each requirement's alert limits.  Whether the nav computer *knew* it (its
    protection levels) is ``integrity_summary``'s business."""
    e = np.asarray(err_enu_m, float)
    w = sample_durations_s(t_s)
    total = float(w.sum())
    h = np.hypot(e[:, 0], e[:, 1]) if e.size else np.zeros(0)
    v = np.abs(e[:, 2]) if e.size else np.zeros(0)
    out = {}
    for r in REQUIREMENTS:
        ok_h, ok_v = h <= r.hal_m, v <= r.val_m
        ok = ok_h & ok_v
        out[r.name] = {
            "hal_m": r.hal_m,
            "val_m": r.val_m,
            "time_error_within_al_s": float(w[ok].sum()),
            "fraction_error_within_al": float(w[ok].sum() / total) if total > 0 else float("nan"),
            "time_error_over_hal_s": float(w[~ok_h].sum()),
            "time_error_over_val_s": float(w[~ok_v].sum()),
        }
    return out


def stanford_counts(err_m: np.ndarray, pl_m: np.ndarray, al_m: float) -> dict:
    """The regions of a Stanford diagram (error against protection level, one axis), counted
    per sample (the WAAS test team's convention, Stanford GPS Lab):

    - ``nominal``: error <= PL <= AL
    - ``misleading``: PL < error <= AL, PL <= AL (misleading information, MI)
    - ``hazardously_misleading``: error > AL while PL <= AL (HMI)
    - ``unavailable``: PL > AL (the operation is not available; ``unavailable_misleading`` is
      the part of it where also error > PL)

    Samples whose PL was not computed (NaN) are ``no_pl`` and in no region; an infinite PL (not
    available) is unavailable."""
    e = np.abs(np.asarray(err_m, float))
    p = np.asarray(pl_m, float)
    has = ~np.isnan(p) & np.isfinite(e)
    e, p = e[has], p[has]
    avail = p <= al_m
    over = e > p
    n = int(has.sum())
    hmi = avail & (e > al_m)
    mi = avail & over & ~hmi
    return {
        "alert_limit_m": float(al_m),
        "samples": n,
        "no_pl": int((~has).sum()),
        "nominal": int((avail & ~over).sum()),
        "misleading": int(mi.sum()),
        "hazardously_misleading": int(hmi.sum()),
        "unavailable": int((~avail).sum()),
        "unavailable_misleading": int((~avail & over).sum()),
        "availability": float(avail.mean()) if n else None,
        "pl_bounds_error_fraction": float((~over).mean()) if n else None,
        "pl_max_m": float(p[np.isfinite(p)].max()) if np.isfinite(p).any() else None,
        "pl_median_m": float(np.median(p)) if n else None,
    }


def integrity_summary(err_enu_m: np.ndarray, hpl_m: np.ndarray, vpl_m: np.ndarray,
                      hal_m: float, val_m: float) -> dict:
    """Stanford counts for the horizontal (error = sqrt(E^2 + N^2) against HPL / HAL) and the
    vertical (|U| against VPL / VAL) axes."""
    e = np.asarray(err_enu_m, float)
    h = np.hypot(e[:, 0], e[:, 1]) if e.size else np.zeros(0)
    v = np.abs(e[:, 2]) if e.size else np.zeros(0)
    return {"horizontal": stanford_counts(h, hpl_m, hal_m),
            "vertical": stanford_counts(v, vpl_m, val_m)}


def covariance_enu(sig_e, sig_n, sig_u, cov_en, cov_eu, cov_nu) -> np.ndarray:
    """(N, 3, 3) position covariance from the nav csv's sigma and covariance columns."""
    se, sn, su = (np.asarray(x, float) for x in (sig_e, sig_n, sig_u))
    cen, ceu, cnu = (np.nan_to_num(np.asarray(x, float)) for x in (cov_en, cov_eu, cov_nu))
    p = np.empty((len(se), 3, 3))
    p[:, 0, 0], p[:, 1, 1], p[:, 2, 2] = se**2, sn**2, su**2
    p[:, 0, 1] = p[:, 1, 0] = cen
    p[:, 0, 2] = p[:, 2, 0] = ceu
    p[:, 1, 2] = p[:, 2, 1] = cnu
    return p


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared e' P^-1 e per sample (Bar-Shalom, Li, Kirubarajan,
    Estimation with Applications to Tracking and Navigation, 5.4.2)."""
    e = np.asarray(err, float)
    sol = np.linalg.solve(cov, e[..., None])[..., 0]
    return np.einsum("ni,ni->n", e, sol)


def chi2_mean_bounds(dof: int, n: int, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided ``prob`` interval of the average of ``n`` independent chi-square(dof) NEES values:
    n * mean ~ chi2(n * dof) (Bar-Shalom et al. 5.4.2); e.g. dof 11, n 50 -> [9.74, 12.34]."""
    a = (1.0 - prob) / 2.0
    return (float(stats.chi2.ppf(a, dof * n) / n), float(stats.chi2.ppf(1 - a, dof * n) / n))


def nees_summary(err: np.ndarray, cov: np.ndarray) -> dict:
    """Mean 3-D position NEES and its chi-square 95 % bounds.

    The bounds on the mean assume independent samples, which consecutive filter outputs are not,
    so ``fraction_in_per_sample_95`` (share of samples inside the chi2(3) 95 % interval, about
    0.95 for a consistent filter) is the more robust single-run check; the campaign averages
    across runs, where independence holds."""
    q = nees(err, cov)
    ok = np.isfinite(q)
    q = q[ok]
    dof = 3
    if q.size == 0:
        return {"dof": dof, "samples": 0}
    lo1, hi1 = stats.chi2.ppf([0.025, 0.975], dof)
    lo, hi = chi2_mean_bounds(dof, int(q.size))
    mean = float(q.mean())
    return {
        "dof": dof,
        "samples": int(q.size),
        "mean": mean,
        "median": float(np.median(q)),
        "bounds_95_mean_independent": [lo, hi],
        "per_sample_95": [float(lo1), float(hi1)],
        "fraction_in_per_sample_95": float(np.mean((q >= lo1) & (q <= hi1))),
        "fraction_over_per_sample_95": float(np.mean(q > hi1)),
        "consistent_mean": bool(lo <= mean <= hi),
    }


def within_3sigma_fraction(err: np.ndarray, sig_enu: np.ndarray) -> list[float]:
    """Per axis, the share of samples whose error lies inside the nav computer's own +/-3 sigma."""
    e, s = np.asarray(err, float), np.asarray(sig_enu, float)
    return [float(np.mean(np.abs(e[:, k]) <= 3.0 * s[:, k])) for k in range(3)]
