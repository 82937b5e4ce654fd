"""Monte Carlo campaigns: ``run_campaign(scenario, runs, out_dir)`` (``archytas campaign``).

N runs of one scenario with seeds ``base + i`` (base = the scenario's seed or
``overrides["seed"]``), in fast mode, up to ``jobs`` at once; each run gets its own Zenoh port,
CAN channel and MAVLink port so runs never hear each other.  A failed run is recorded and the
others go on.  Aggregates, per estimator:

- accuracy: the per-run horizontal/vertical 95 % figures (mean, worst) and the pooled mean and
  sigma of the per-axis errors (seed Table 4.2 layout);
- consistency: the Monte Carlo average NEES.  At each output time k the position NEES of the N
  runs is averaged; for a consistent filter N * mean ~ chi2(3N), so the mean must lie within
  ``metrics.chi2_mean_bounds(3, N)`` at about 95 % of the times (Bar-Shalom et al. 5.4.2; for
  11 states and 50 runs the interval is [9.74, 12.34]).

Writes ``campaign.json``, ``campaign.md`` and ``campaign_nees.png`` into ``out_dir``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from archytas.runio import write_atomic
from ground_station import metrics, runio

_port_lock = threading.Lock()
_ports_taken: set[int] = set()


def _free_port(kind: int) -> int:
    """A free loopback port not handed out before in this process (runs start concurrently)."""
    with _port_lock:
        for _ in range(100):
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind(("127.0.0.1", 0))
                p = s.getsockname()[1]
            if p not in _ports_taken:
                _ports_taken.add(p)
                return p
    raise RuntimeError("no free port")


def nees_series(run_dir: Path, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(time since scenario start, position NEES) of one estimator of one run folder, inside the
    evaluation window; None when the nav output has no covariance."""
    from ground_station.evaluate import approach_window

    geo = runio.load_geometry(run_dir)
    truth = runio.load_truth(run_dir, geo)
    c = runio.read_csv_columns(run_dir / f"nav_{name}.csv")
    if not c or not all(k in c for k in ("sig_e_m", "sig_n_m", "sig_u_m")):
        return None
    t = c["gps_s"]
    ref, inside = runio.interp_truth(truth, t)
    err = runio.nav_enu(c, geo) - ref
    z = np.zeros(len(t))
    cov = metrics.covariance_enu(
        c["sig_e_m"],
        c["sig_n_m"],
        c["sig_u_m"],
        c.get("cov_en_m2", z),
        c.get("cov_eu_m2", z),
        c.get("cov_nu_m2", z),
    )
    ok = inside & np.isfinite(err).all(axis=1) & np.isfinite(cov).all(axis=(1, 2))
    ok &= (c["sig_e_m"] > 0) & (c["sig_n_m"] > 0) & (c["sig_u_m"] > 0)
    w = approach_window(geo, truth)
    if w is not None:
        ok &= (t >= w[0]) & (t <= w[1])
    if not ok.any():
        return None
    return t[ok] - geo.start_gps_s, metrics.nees(err[ok], cov[ok])


def monte_carlo_nees(series: list[tuple[np.ndarray, np.ndarray]], dt_s: float = 0.1) -> dict:
    """Average NEES across runs on a common time grid (nearest sample within dt/2 per run)."""
    n = len(series)
    if n == 0:
        return {"runs": 0}
    t_lo = max(s[0][0] for s in series)
    t_hi = min(s[0][-1] for s in series)
    if t_hi <= t_lo:
        return {"runs": n, "error": "runs do not overlap in time"}
    grid = np.arange(t_lo, t_hi + 1e-9, dt_s)
    vals = np.full((n, len(grid)), np.nan)
    for i, (t, q) in enumerate(series):
        j = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
        j = np.where(np.abs(t[j - 1] - grid) <= np.abs(t[j] - grid), j - 1, j)
        good = np.abs(t[j] - grid) <= dt_s / 2
        vals[i, good] = q[j[good]]
    full = np.isfinite(vals).all(axis=0)
    avg = vals[:, full].mean(axis=0)
    lo, hi = metrics.chi2_mean_bounds(3, n)
    inside = (avg >= lo) & (avg <= hi)
    return {
        "runs": n, "dof": 3, "times": int(full.sum()), "bounds_95": [lo, hi],
        "mean": float(avg.mean()) if avg.size else None,
        "fraction_of_times_within_bounds": float(inside.mean()) if avg.size else None,
        "fraction_above": float((avg > hi).mean()) if avg.size else None,
        "fraction_below": float((avg < lo).mean()) if avg.size else None,
        "_t": grid[full], "_avg": avg,
    }


def _aggregate(results: list[dict], out_dir: Path) -> dict:
    ok = [r for r in results if r.get("ok")]
    ests = sorted({e for r in ok for e in (r["report"].get("navigation") or {})})
    agg: dict[str, dict] = {}
    for name in ests:
        per = [(r, r["report"]["navigation"][name]) for r in ok
               if name in (r["report"].get("navigation") or {})]
        per = [(r, e) for r, e in per if e.get("samples")]
        if not per:
            continue
        h95 = np.array([e["horizontal_95_m"] for _, e in per])
        v95 = np.array([e["vertical_95_m"] for _, e in per])
        means = np.array([e["position_error_enu_m"]["mean"] for _, e in per])
        stds = np.array([e["position_error_enu_m"]["std"] for _, e in per])
        ns = np.array([e["samples"] for _, e in per], float)
        # pooled mean and sigma from per-run (n, mean, std): law of total variance
        pm = (ns[:, None] * means).sum(0) / ns.sum()
        pvar = (((ns[:, None] - 1) * stds**2).sum(0) + (ns[:, None] * (means - pm) ** 2).sum(0)) / (
            ns.sum() - 1)
        a = {
            "runs": len(per),
            "position_error_enu_m": {"mean": pm.tolist(), "std": np.sqrt(pvar).tolist()},
            "horizontal_95_m": {"mean": float(h95.mean()), "max": float(h95.max()),
                                "min": float(h95.min())},
            "vertical_95_m": {"mean": float(v95.mean()), "max": float(v95.max()),
                              "min": float(v95.min())},
            "requirements_met_all_runs": {
                q.name: bool((h95 <= q.horizontal_95_m).all() and (v95 <= q.vertical_95_m).all())
                for q in metrics.REQUIREMENTS},
        }
        series = []
        for r, _ in per:
            try:
                s = nees_series(Path(r["run_dir"]), name)
            except (OSError, KeyError, ValueError):
                s = None
            if s is not None:
                series.append(s)
        if series:
            mc = monte_carlo_nees(series)
            t, avg = mc.pop("_t", None), mc.pop("_avg", None)
            a["nees"] = mc
            if t is not None and len(t):
                from ground_station import plots

                a["nees_plot"] = plots.nees_plot(out_dir / f"campaign_nees_{name}.png",
                                                 {f"{name} (average of {len(series)})": (t, avg)},
                                                 tuple(mc["bounds_95"]))
        agg[name] = a
    return agg


def _markdown(c: dict) -> str:
    L = [f"# Monte Carlo campaign: {c['scenario']}, {c['runs']} runs", "",
         f"Seeds {c['seeds'][0]}..{c['seeds'][-1]}; {c['succeeded']} succeeded, "
         f"{c['failed']} failed; "
         f"wall {c['wall_s']:.1f} s with {c['jobs']} in parallel.", ""]
    for name, a in c["estimators"].items():
        pe = a["position_error_enu_m"]
        L += [f"## {name} ({a['runs']} runs)", "",
              "| | X error [m] | Y error [m] | Z error [m] |", "|---|---|---|---|",
              "| μ (pooled) | " + " | ".join(f"{v:.4f}" for v in pe["mean"]) + " |",
              "| σ (pooled) | " + " | ".join(f"{v:.4f}" for v in pe["std"]) + " |", "",
              f"Horizontal 95 %: mean {a['horizontal_95_m']['mean']:.2f} m, worst "
              f"{a['horizontal_95_m']['max']:.2f} m; vertical 95 %: mean "
              f"{a['vertical_95_m']['mean']:.2f} m, worst {a['vertical_95_m']['max']:.2f} m.", "",
              "Requirements met in every run: " + ", ".join(
                  f"{k} {'yes' if v else 'no'}" for k, v in a["requirements_met_all_runs"].items())
              + "."]
        n = a.get("nees")
        if n and n.get("mean") is not None:
            L += ["", f"Monte Carlo average NEES (3-D position, {n['runs']} runs): mean "
                      f"{n['mean']:.2f}; chi-square 95 % bounds [{n['bounds_95'][0]:.2f}, "
                      f"{n['bounds_95'][1]:.2f}]; inside at "
                      f"{100 * n['fraction_of_times_within_bounds']:.1f} % of {n['times']} times."]
            if a.get("nees_plot"):
                L += ["", f"![NEES]({a['nees_plot']})"]
        L.append("")
    if c["failures"]:
        L += ["## Failed runs", ""] + [f"- seed {f['seed']}: {f['error']}" for f in c["failures"]]
    return "\n".join(L) + "\n"


class _Bar:
    def __init__(self, total: int, enabled: bool = True):
        self.total, self.done, self.failed, self.enabled = total, 0, 0, enabled
        self.t0 = time.monotonic()

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        if self.enabled:
            w = 30
            k = int(w * self.done / max(self.total, 1))
            sys.stderr.write(f"\rcampaign [{'#' * k}{'.' * (w - k)}] {self.done}/{self.total}"
                             f" failed {self.failed}  {time.monotonic() - self.t0:.0f} s")
            sys.stderr.flush()
            if self.done == self.total:
                sys.stderr.write("\n")


def run_campaign(scenario: str, runs: int, out_dir: Path, jobs: int | None = os.cpu_count(),
                 overrides: dict | None = None, progress: bool = True) -> dict:
    """Run ``runs`` seeds of ``scenario`` in parallel (``jobs`` at once) through
    ``archytas.app.launcher.run`` and write one campaign report; returns the campaign dict."""
    from archytas.app import launcher
    from archytas.scenario import load_scenario

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ov = dict(overrides or {})
    base = int(ov.pop("seed", None) if ov.get("seed") is not None else load_scenario(scenario).seed)
    ov.setdefault("mode", "fast")
    seeds = [base + i for i in range(runs)]
    jobs = max(1, min(jobs or 1, runs))
    bar = _Bar(runs, progress)
    t0 = time.monotonic()

    def one(i: int, seed: int) -> dict:
        run_dir = out_dir / f"run-{i:03d}-s{seed}"
        try:
            rep = launcher.run(
                scenario, out_dir=run_dir, overrides={**ov, "seed": seed}, progress=False,
                zenoh_port=_free_port(socket.SOCK_STREAM),
                can_channel=f"239.74.67.{10 + i % 240}:{_free_port(socket.SOCK_DGRAM)}",
                mavlink_port=_free_port(socket.SOCK_DGRAM), dashboard_port=0)
            return {"index": i, "seed": seed, "run_dir": str(run_dir), "ok": True, "report": rep}
        except Exception as exc:  # noqa: BLE001 - a failed run is reported, the others go on
            return {"index": i, "seed": seed, "run_dir": str(run_dir), "ok": False,
                    "error": f"{type(exc).__name__}: {exc}"}

    results: list[dict] = []
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = [pool.submit(one, i, s) for i, s in enumerate(seeds)]
        for f in as_completed(futs):
            r = f.result()
            results.append(r)
            bar.update(r["ok"])
    results.sort(key=lambda r: r["index"])
    camp = {
        "scenario": scenario, "runs": runs, "seeds": seeds, "jobs": jobs, "overrides": ov,
        "wall_s": time.monotonic() - t0,
        "succeeded": sum(r["ok"] for r in results), "failed": sum(not r["ok"] for r in results),
        "failures": [{"seed": r["seed"], "run_dir": r["run_dir"], "error": r["error"]}
                     for r in results if not r["ok"]],
        "results": [{"seed": r["seed"], "run_dir": r["run_dir"], "ok": r["ok"],
                     **({"estimators": {n: {k: e.get(k) for k in
                                            ("horizontal_95_m", "vertical_95_m", "samples")}
                                        for n, e in (r["report"].get("navigation") or {}).items()}}
                        if r["ok"] else {"error": r["error"]})}
                    for r in results],
    }
    camp["estimators"] = _aggregate(results, out_dir)
    write_atomic(out_dir / "campaign.json", json.dumps(camp, indent=2, sort_keys=True,
                                                       default=float))
    write_atomic(out_dir / "campaign.md", _markdown(camp))
    camp["report_md"] = str(out_dir / "campaign.md")
    return camp


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="archytas campaign", description="Monte Carlo over seeds")
    p.add_argument("scenario")
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--jobs", type=int, default=os.cpu_count())
    p.add_argument("--seed", type=int, default=None, help="base seed (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, dest="duration_s")
    p.add_argument("--profile", default=None)
    p.add_argument("--estimator", default=None)
    p.add_argument("--imu-grade", default=None)
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    ov = {"seed": a.seed, "duration_s": a.duration_s, "gnss.profile": a.profile,
          "nav.estimator": a.estimator, "imu.grade": a.imu_grade}
    ov = {k: v for k, v in ov.items() if v is not None}
    out = a.out or Path("runs") / f"campaign-{a.scenario}-{time.strftime('%Y%m%d-%H%M%S')}"
    c = run_campaign(a.scenario, a.runs, out, a.jobs, ov, progress=not a.quiet)
    print(_markdown(c))
    print(f"campaign report: {out / 'campaign.md'}")
    return 0 if c["succeeded"] else 1


if __name__ == "__main__":
    sys.exit(cli())
