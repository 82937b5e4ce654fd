"""The seed's Table 4.2 on the bench: the complementary filter's position error, mean and sigma per
axis, with and without accelerometer inputs, on the seed's verification flight (IV.C).

    python -m bench.bench_table_4_2              # 20 seeds per sky (about 8 min on 2 cores)
    python -m bench.bench_table_4_2 --runs 4     # a quick look

Flight: the half-doublet scenario (thesis-1994 errors and IMU, no datalink latency) for the seed's
30 s ("zero degree elevator from 20 to 30 seconds", IV.C), seeds 1994.., in two skies:

- ``seed-appendix-a``: the seed's six satellites (Appendix A's lines of sight, DOP 1.15 / 1.28 /
  4.31 east / north / up) flown on GPS orbits (archytas/gnss/seed_sky.py);
- ``nominal-24``: the nominal constellation over 45 N 45 E at 13:00 local (eight in view).

The seed's statistic is one 30 s run's mean and sigma over time (its Table 4.2: w/o accel sigma
6.323 / 5.194 / 14.84 m, with 6.594 / 5.174 / 14.86 m; mu with 1.679 / 0.4093 / 2.0084 m).  Ours
is the same per run, in two windows: the whole run from the filter's first estimate (the seed's
window, start transient included) and 10-30 s (settled: the filter's 3 rad/s bandwidth settles in
well under a second, its initial velocity error in about 8 s).  Reported: per-run sigma, median
and 10-90 % range over seeds, the runs within +-30 % of the seed's sigma (issue 12's tolerance),
and the with-minus-without accelerometer difference (the seed: "slightly greater standard
deviation" and "a significant, non-zero mean error" with them).  Writes
``bench/results/table_4_2.md`` and ``table_4_2.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from archytas.app.campaign import run_campaign
from ground_station import metrics, runio

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
# seed Table 4.2 (x = east, y = north, z = up)
SEED_SIGMA_NOACCEL_M = (6.323, 5.194, 14.84)
SEED_SIGMA_ACCEL_M = (6.594, 5.174, 14.86)
SEED_MU_NOACCEL_M = (0.0200, -0.4481, 0.0607)
SEED_MU_ACCEL_M = (1.679, 0.4093, 2.0084)
TOLERANCE = 0.30  # issue 12: sigma per axis within +-30 % of the seed's
RUN_S = 30.0  # the seed's half-doublet run
SETTLED_S = 10.0
ESTIMATORS = ("complementary-noaccel", "complementary")
SKIES = ("seed-appendix-a", "nominal-24")


def _errors(run_dir: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t since the first estimate [s], error ENU [m]) of one estimator of a run folder."""
    geo = runio.load_geometry(run_dir)
    truth = runio.load_truth(run_dir, geo)
    c = runio.read_csv_columns(run_dir / f"nav_{name}.csv")
    t = c["gps_s"]
    nav = runio.nav_enu(c, geo)
    ref, inside = runio.interp_truth(truth, t)
    keep = inside & np.isfinite(nav).all(axis=1)
    err = metrics.position_errors_enu(nav[keep], ref[keep])
    t = t[keep]
    return t - t[0], err


def _run_stats(run_dir: Path) -> dict:
    out = {}
    for name in ESTIMATORS:
        t, err = _errors(run_dir, name)
        w = {}
        for key, lo in (("whole", 0.0), ("settled", SETTLED_S)):
            sel = (t >= lo) & (t <= RUN_S)
            w[key] = {"mu": err[sel].mean(axis=0).tolist(), "sigma": err[sel].std(axis=0).tolist(),
                      "samples": int(sel.sum())}
        out[name] = w
    return out


def _sky(sky: str, runs: int, jobs: int, work: Path) -> dict:
    shutil.rmtree(work / sky, ignore_errors=True)  # a campaign keeps the runs it finds
    camp = run_campaign("half-doublet", runs, work / sky, jobs,
                        {"seed": 1994, "gnss.profile": "thesis-1994"}, progress=True,
                        sweep={"set": {"gnss.constellation": sky, "duration_s": RUN_S,
                                       "nav.replays": ["complementary-noaccel"]}})
    per_run = [{"seed": r["seed"], **_run_stats(Path(r["run_dir"]))}
               for r in camp["results"] if r["ok"]]
    return {"sky": sky, "runs": runs, "failed": camp["failed"], "wall_s": camp["wall_s"],
            "per_run": per_run}


def _summary(c: dict) -> dict:
    s: dict = {}
    seed_sigma = {"complementary-noaccel": SEED_SIGMA_NOACCEL_M,
                  "complementary": SEED_SIGMA_ACCEL_M}
    for name in ESTIMATORS:
        s[name] = {}
        for win in ("whole", "settled"):
            sig = np.array([r[name][win]["sigma"] for r in c["per_run"]])
            mu = np.array([r[name][win]["mu"] for r in c["per_run"]])
            ref = np.array(seed_sigma[name])
            inside = np.abs(sig / ref - 1.0) <= TOLERANCE
            s[name][win] = {
                "sigma_median": np.median(sig, axis=0).tolist(),
                "sigma_p10": np.percentile(sig, 10, axis=0).tolist(),
                "sigma_p90": np.percentile(sig, 90, axis=0).tolist(),
                "mu_median": np.median(mu, axis=0).tolist(),
                "abs_mu_median": np.median(np.abs(mu), axis=0).tolist(),
                "runs_within_30pct": inside.sum(axis=0).tolist(),
                "runs_all_axes_within_30pct": int(inside.all(axis=1).sum()),
            }
    for win in ("whole", "settled"):
        d_sig = np.array([np.subtract(r["complementary"][win]["sigma"],
                                      r["complementary-noaccel"][win]["sigma"])
                          for r in c["per_run"]])
        d_mu = np.array([np.abs(r["complementary"][win]["mu"])
                         - np.abs(r["complementary-noaccel"][win]["mu"]) for r in c["per_run"]])
        s[f"accel_minus_noaccel/{win}"] = {
            "sigma_median": np.median(d_sig, axis=0).tolist(),
            "sigma_runs_greater_with_accel": (d_sig > 0).sum(axis=0).tolist(),
            "abs_mu_median": np.median(d_mu, axis=0).tolist(),
        }
    return s


def _v(x, nd=2) -> str:
    return " / ".join(f"{v:.{nd}f}" for v in x)


def _markdown(res: dict) -> str:
    L = ["# The seed's Table 4.2 on the bench (bench/bench_table_4_2.py)", "",
         "Half-doublet, thesis-1994, the seed's 30 s; per run the mean and sigma over time of the "
         "complementary filter's position error (x = east, y = north, z = up), as the seed's "
         "table; median and 10-90 % range over seeds.  Seed: w/o accel sigma "
         f"{_v(SEED_SIGMA_NOACCEL_M)} m, with {_v(SEED_SIGMA_ACCEL_M)} m, mu with "
         f"{_v(SEED_MU_ACCEL_M)} m (w/o {_v(SEED_MU_NOACCEL_M)} m).", ""]
    for sky, c in res.items():
        s = c["summary"]
        n = len(c["per_run"])
        L += [f"## sky `{sky}`: {n} of {c['runs']} seeds, wall {c['wall_s']:.0f} s", "",
              "| estimator | window | sigma median [m] | sigma 10-90 % [m] | |mu| median [m] | "
              f"runs within +-30 % of the seed's sigma (E / N / U; all three) of {n} |",
              "|---|---|---|---|---|---|"]
        for name in ESTIMATORS:
            for win, label in (("whole", "0-30 s (the seed's)"),
                               ("settled", f"{SETTLED_S:.0f}-30 s (settled)")):
                x = s[name][win]
                rng = " / ".join(f"{a:.1f}-{b:.1f}" for a, b in zip(x["sigma_p10"],
                                                                    x["sigma_p90"], strict=True))
                L.append(f"| {name} | {label} | {_v(x['sigma_median'])} | {rng} | "
                         f"{_v(x['abs_mu_median'])} | "
                         f"{' / '.join(map(str, x['runs_within_30pct']))}; "
                         f"{x['runs_all_axes_within_30pct']} |")
        L += ["", "With minus without accelerometers (median over seeds; the seed: sigma "
                  "+0.27 / -0.02 / +0.02 m, |mu| +1.66 / -0.04 / +1.95 m):", ""]
        for win in ("whole", "settled"):
            d = s[f"accel_minus_noaccel/{win}"]
            L.append(f"- {win}: sigma {_v(d['sigma_median'], 3)} m (greater with accelerometers "
                     f"in {' / '.join(map(str, d['sigma_runs_greater_with_accel']))} of {n} "
                     f"runs), |mu| {_v(d['abs_mu_median'], 3)} m")
        L.append("")
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    work = a.out / "table-4-2-runs"
    res = {}
    for sky in SKIES:
        c = _sky(sky, a.runs, a.jobs, work)
        c["summary"] = _summary(c)
        res[sky] = c
    (a.out / "table_4_2.json").write_text(json.dumps(res, indent=2, default=float))
    md = _markdown(res)
    (a.out / "table_4_2.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
