"""Cost of integer ambiguity resolution (nav_computer/estimators/rtk/ambiguity.py): p50 / p99 of
``resolve`` (full ILS + ratio test + bootstrapped success rate, partial fixing on failure) for
n = 6, 8, 10, 12 double-differenced ambiguities with realistic RTK float covariances, and how
often it fixes (and fixes right).  Writes bench/results/ambiguity.md.

    python -m bench.bench_ambiguity [--geometries 40] [--draws 25]

The float covariances: n + 1 satellites (elevation 10..85 deg, azimuth uniform, seeded), the
highest as DD reference; a static baseline estimated with its L1 ambiguities from ``epochs``
epochs at 1 Hz of DD code (zenith sigma 0.3 m) and DD carrier phase (3 mm), per-satellite
sigma / sin(elevation), the DD correlation (sigma_i^2 + sigma_ref^2 on the diagonal,
sigma_ref^2 off it) kept; satellites move at the GPS rate (~0.5 deg/min).  The ambiguity block
of the inverse normal matrix, in cycles^2, is Q; the float ambiguities are drawn around integer
truths with that covariance.  Short windows give the hard, strongly correlated problems an
RTK filter sees shortly after a (re)start, longer ones the easy ones.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]

from nav_computer.estimators.rtk.ambiguity import decorrelate, ils, resolve  # noqa: E402

L1_WAVELENGTH_M = 299792458.0 / 1575.42e6
SIGMA_CODE_M = 0.3
SIGMA_PHASE_M = 0.003
SAT_RATE_RAD_S = math.radians(0.5) / 60.0


def float_covariance(rng: np.random.Generator, n_amb: int, epochs: int) -> np.ndarray:
    """Q [cycles^2] of n_amb DD L1 ambiguities after ``epochs`` 1-Hz epochs (see module doc)."""
    ns = n_amb + 1
    el0 = rng.uniform(math.radians(10.0), math.radians(85.0), ns)
    az0 = rng.uniform(0.0, 2.0 * math.pi, ns)
    del_el = rng.choice([-1.0, 1.0], ns) * SAT_RATE_RAD_S
    del_az = rng.choice([-1.0, 1.0], ns) * SAT_RATE_RAD_S
    ref = int(np.argmax(el0))
    other = [i for i in range(ns) if i != ref]
    Dm = np.zeros((n_amb, ns))  # DD operator: sat i minus the reference
    Dm[np.arange(n_amb), other] = 1.0
    Dm[:, ref] = -1.0
    nx = 3 + n_amb  # baseline [m], ambiguities [cycles]
    Nmat = np.zeros((nx, nx))
    for t in range(epochs):
        el = np.clip(el0 + del_el * t, math.radians(5.0), math.radians(89.0))
        az = az0 + del_az * t
        los = np.column_stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
        G = Dm @ (-los)  # DD range change per baseline metre
        w_scale = 1.0 / np.sin(el) ** 2
        for sigma0, has_amb in ((SIGMA_CODE_M, False), (SIGMA_PHASE_M, True)):
            R = Dm @ np.diag(sigma0**2 * w_scale) @ Dm.T  # DD covariance [m^2]
            H = np.zeros((n_amb, nx))
            H[:, :3] = G
            if has_amb:
                H[:, 3:] = L1_WAVELENGTH_M * np.eye(n_amb)
            Nmat += H.T @ np.linalg.solve(R, H)
    P = np.linalg.inv(Nmat)
    Q = P[3:, 3:]
    return 0.5 * (Q + Q.T)


def _pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.array(x) * 1e3, q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--geometries", type=int, default=40, help="covariances per n and window")
    ap.add_argument("--draws", type=int, default=25, help="float draws per covariance")
    args = ap.parse_args()
    rng = np.random.default_rng(20261217)
    rows = []
    for n in (6, 8, 10, 12):
        t_res: list[float] = []
        c_res: list[float] = []
        t_ils: list[float] = []
        t_dec: list[float] = []
        n_fix = n_right = n_partial = 0
        total = 0
        fixed_counts: list[int] = []
        for g in range(args.geometries):
            epochs = (1, 5, 20, 60)[g % 4]
            Q = float_covariance(rng, n, epochs)
            Lq = np.linalg.cholesky(Q)
            for _ in range(args.draws):
                truth = rng.integers(-10**6, 10**6, n)
                a = truth + Lq @ rng.normal(size=n)
                t0 = time.perf_counter()
                c0 = time.process_time()
                fix = resolve(a, Q)
                c_res.append(time.process_time() - c0)
                t_res.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                ils(a, Q)
                t_ils.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                decorrelate(Q)
                t_dec.append(time.perf_counter() - t0)
                total += 1
                if fix.fixed:
                    n_fix += 1
                    n_partial += int(fix.n_float > 0)
                    n_right += int(np.array_equal(fix.values, truth[fix.index]))
                    fixed_counts.append(int(fix.index.size))
        rows.append((n, total, _pct(t_res, 50), _pct(t_res, 99), _pct(c_res, 50), _pct(c_res, 99),
                     _pct(t_ils, 50), _pct(t_dec, 50), n_fix / total, n_partial / total,
                     (n_right / n_fix) if n_fix else math.nan,
                     float(np.mean(fixed_counts)) if fixed_counts else math.nan))
        r = rows[-1]
        print(f"n={n:2d}  resolve wall p50 {r[2]:6.3f} ms  p99 {r[3]:6.3f} ms, cpu p50 {r[4]:6.3f}"
              f" ms  p99 {r[5]:6.3f} ms | ils p50 {r[6]:6.3f} ms | decorrelate p50 {r[7]:6.3f} ms"
              f" | fixed {r[8]:.3f} (partial {r[9]:.3f}), correct {r[10]:.4f} of fixes,"
              f" mean fixed {r[11]:.1f}  [{total} problems]")
    load = os.getloadavg()
    out = ROOT / "bench" / "results" / "ambiguity.md"
    lines = [
        "# Integer ambiguity resolution (bench/bench_ambiguity.py)",
        "",
        f"{args.geometries} seeded DD L1 float covariances per n (windows of 1, 5, 20, 60 epochs"
        f" at 1 Hz, code 0.3 m / phase 3 mm zenith, sigma / sin(el)), {args.draws} float draws"
        " each; `resolve` with its defaults (ratio >= 3, bootstrapped success rate >= 0.999,"
        " min_fixed 4, partial fixing by largest conditional variance).  Per call: wall clock"
        " (perf_counter) and this process's CPU time (process_time); the machine has 2 cores"
        f" and a load average of {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min)"
        " at the end of the run, so wall clock includes waiting for a core; CPU time is the cost"
        " of the algorithm.  `ils`: one full ILS (2 candidates); `decorrelate`: the Z-transform"
        " alone (both wall clock).",
        "",
        "| n | problems | resolve wall p50 [ms] | wall p99 [ms] | resolve CPU p50 [ms] |"
        " CPU p99 [ms] | ils p50 [ms] | decorrelate p50 [ms] | fixed | of which partial |"
        " correct fixes | mean fixed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.3f} | {r[4]:.3f} | {r[5]:.3f} |"
                     f" {r[6]:.3f} | {r[7]:.3f} | {r[8]:.3f} | {r[9]:.3f} | {r[10]:.4f} |"
                     f" {r[11]:.1f} |")
    lines += [
        "",
        "`fixed`: fraction of problems with a fix (full or partial); `of which partial`: fraction"
        " fixed with some ambiguities left float; `correct fixes`: fraction of fixes whose"
        " integers are all the truth; `mean fixed`: ambiguities per fix.",
        "",
    ]
    out.write_text("\n".join(lines))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
