"""The RTK/INS estimator on recorded approaches: time to first fix, fix rate, accuracy while
fixed, wrong fixes, consistency, the cost of an RTK epoch and the replay speed against the EKF.

    python bench/bench_rtk.py                       # the runs of bench_accuracy's approach campaign
    python bench/bench_rtk.py --runs-dir DIR        # run-*/ folders of any approach campaign

Each run folder is replayed with ``ekf`` and with ``rtk`` (nav computer alone on the recorded
wires, ``nav_computer.replay``), one after the other in this process, so the speed figures are
ratios measured in one run.  Accuracy is over the evaluation window (3 NM to touchdown, the
ground station's ``approach_window``).  A wrong fix: a sample flagged ``rtk_fixed`` whose 3-D
error exceeds one L1 cycle (0.19 m; a correct fix leaves the carrier's centimetres).  Writes
``bench/results/rtk.md`` and ``rtk.json``; the README's RTK figures are copied from there.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ground_station import evaluate, metrics, runio
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.estimators.rtk.estimator import RtkEstimator
from nav_computer.replay import replay

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
RUNS = OUT / "accuracy-runs" / "approach-modern"

_epoch_ns: list[int] = []


def _timed_fuse(orig):
    def fuse(self, epoch):
        c0 = time.thread_time_ns()  # CPU time: the machine is shared, wall time is not ours
        out = orig(self, epoch)
        _epoch_ns.append(time.thread_time_ns() - c0)
        return out
    return fuse


def _replay(run: Path, estimator: str, out: Path):
    c0, w0 = time.process_time(), time.perf_counter()
    nc = replay(run, estimator, out)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    span = nc.report()["sim_span_s"]
    extra = nc.estimator.report_extra(nc.start_gps_s)
    path = nc.files.nav_path
    nc.close()
    return path, span / cpu, span / wall, extra


def _evaluate(run: Path, nav_csv: Path) -> dict:
    geo = runio.load_geometry(run)
    truth = runio.load_truth(run, geo)
    window = evaluate.approach_window(geo, truth)
    c = runio.read_csv_columns(nav_csv)
    t = c["gps_s"]
    nav = runio.nav_enu(c, geo)
    ref, inside = runio.interp_truth(truth, t)
    sel = inside & np.isfinite(nav).all(axis=1)
    if window is not None:
        sel &= (t >= window[0]) & (t <= window[1])
    err = nav[sel] - ref[sel]
    fixed = np.array(["rtk_fixed" in str(f) for f in c["flags"][sel].tolist()])
    out = metrics.error_summary(err)
    res = {"h95_m": out["horizontal_95_m"], "v95_m": out["vertical_95_m"],
           "fixed_fraction": float(fixed.mean()) if fixed.size else 0.0}
    sig = np.column_stack([c[k][sel] for k in ("sig_e_m", "sig_n_m", "sig_u_m")])
    cov = metrics.covariance_enu(sig[:, 0], sig[:, 1], sig[:, 2],
                                 *[c[k][sel] for k in ("cov_en_m2", "cov_eu_m2", "cov_nu_m2")])
    res["nees_mean"] = float(np.mean(metrics.nees(err, cov)))
    if fixed.any():
        ef = err[fixed]
        res["fixed_h95_m"] = float(np.percentile(np.hypot(ef[:, 0], ef[:, 1]), 95))
        res["fixed_v95_m"] = float(np.percentile(np.abs(ef[:, 2]), 95))
        res["fixed_nees_mean"] = float(np.mean(metrics.nees(ef, cov[fixed])))
        wrong = fixed & (np.linalg.norm(err, axis=1) > L1_WAVELENGTH_M)
        dt = float(np.median(np.diff(t[sel]))) if sel.sum() > 1 else 0.02
        longest, cur = 0, 0
        for w in wrong:
            cur = cur + 1 if w else 0
            longest = max(longest, cur)
        res["wrong_fix_samples"] = int(wrong.sum())
        res["wrong_fix_longest_s"] = longest * dt
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs-dir", type=Path, default=RUNS)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args(argv)
    runs = sorted(d for d in a.runs_dir.glob("run-*") if (d / "rover.ubx").exists())
    if not runs:
        raise SystemExit(f"no run folders under {a.runs_dir} (run bench/bench_accuracy.py)")
    RtkEstimator.fuse_gnss = _timed_fuse(RtkEstimator.fuse_gnss)  # type: ignore[method-assign]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:  # warm-up: imports, geoid, caches (not timed)
        _replay(runs[0], "ekf", Path(tmp))
    for run in runs:
        with tempfile.TemporaryDirectory() as tmp:
            _, ekf_cpu_x, ekf_wall_x, _ = _replay(run, "ekf", Path(tmp) / "ekf")
            path, rtk_cpu_x, rtk_wall_x, extra = _replay(run, "rtk", Path(tmp) / "rtk")
            ev = _evaluate(run, path)
        rtk = extra["rtk"]
        first = rtk["first_fix_sim_s"]
        carrier = rtk["first_carrier_sim_s"]
        ps_30, ps_reached = _success_rate_figures(rtk.get("success_rate_sim_t", []), carrier)
        rows.append({
            "run": run.name, **ev,
            "time_to_first_fix_s": None if first is None or carrier is None else first - carrier,
            "fix_rate_after_first_fix": rtk["fix_rate_after_first_fix"],
            "success_rate_at_30s": ps_30,
            "success_rate_0999_after_s": ps_reached,
            "wrong_fix_resets": rtk["stats"].get("wrong_fix_resets", 0),
            "slips_detected": rtk["stats"].get("slips_detected", 0)
            + rtk["stats"].get("slips_detected_ref", 0),
            "replay_x_cpu": {"ekf": ekf_cpu_x, "rtk": rtk_cpu_x},
            "replay_x_wall": {"ekf": ekf_wall_x, "rtk": rtk_wall_x},
        })
        print(run.name, json.dumps(rows[-1]), flush=True)
    cost = np.array(_epoch_ns, float) / 1e6
    summary = {
        "runs": len(rows),
        "ttff_median_s": _median([r["time_to_first_fix_s"] for r in rows]),
        "success_rate_at_30s_median": _median([r["success_rate_at_30s"] for r in rows]),
        "success_rate_0999_after_s_median": _median([r["success_rate_0999_after_s"]
                                                     for r in rows]),
        "fixed_runs": sum(1 for r in rows if r["time_to_first_fix_s"] is not None),
        "fix_rate_after_first_fix_median": _median([r["fix_rate_after_first_fix"] for r in rows]),
        "fixed_h95_median_m": _median([r.get("fixed_h95_m") for r in rows]),
        "fixed_v95_median_m": _median([r.get("fixed_v95_m") for r in rows]),
        "h95_median_m": _median([r["h95_m"] for r in rows]),
        "v95_median_m": _median([r["v95_m"] for r in rows]),
        "wrong_fix_longest_s": max((r.get("wrong_fix_longest_s", 0.0) for r in rows),
                                   default=0.0),
        "epoch_cost_ms": {"p50": float(np.percentile(cost, 50)),
                          "p99": float(np.percentile(cost, 99))} if cost.size else None,
        "replay_x_cpu_median": {k: _median([r["replay_x_cpu"][k] for r in rows])
                                for k in ("ekf", "rtk")},
    }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "rtk.json").write_text(json.dumps({"summary": summary, "runs": rows}, indent=1))
    (a.out / "rtk.md").write_text(_markdown(summary, rows, a.runs_dir))
    print((a.out / "rtk.md").read_text())
    return 0


# P_s the issue's target asks for at 30 s: the success-rate gate of the estimator
# (EstimatorConfig.rtk_min_success_rate, 0.999)
_PS_AT_S = 30.0
_PS_GATE = 0.999


def _success_rate_figures(hist, carrier_s):
    """(the float's bootstrapped success rate 30 s after the first carrier, the time after the
    first carrier at which it first reaches 0.999) from the estimator's ``success_rate_sim_t``;
    None where there is no such epoch."""
    if carrier_s is None or not hist:
        return None, None
    at = [ps for t, ps in hist if t >= carrier_s + _PS_AT_S]
    reached = [t - carrier_s for t, ps in hist if ps >= _PS_GATE]
    return (at[0] if at else None), (reached[0] if reached else None)


def _median(xs):
    v = [x for x in xs if x is not None]
    return statistics.median(v) if v else None


def _f(x, fmt="{:.3f}"):
    return "-" if x is None else fmt.format(x)


def _markdown(s: dict, rows: list[dict], runs_dir: Path) -> str:
    where = runs_dir.relative_to(ROOT) if runs_dir.is_relative_to(ROOT) else runs_dir
    lines = [
        "# RTK/INS on the approach (`python bench/bench_rtk.py`)",
        "",
        f"Run folders: `{where}`"
        f" ({s['runs']} runs, replayed with `ekf` and `rtk`); window 3 NM to touchdown.",
        "Speeds are simulated seconds per CPU second of the replay (the machine is shared: "
        "wall time is not ours).",
        "",
        "| run | TTFF [s] | P_s at 30 s / P_s >= 0.999 after [s] | fix rate after first fix | "
        "fixed H95 / V95 [m] | H95 / V95 [m] | "
        "wrong-fix longest [s] | NEES mean (fixed) | replay x (CPU) ekf / rtk |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {_f(r['time_to_first_fix_s'], '{:.0f}')} | "
            f"{_f(r.get('success_rate_at_30s'), '{:.2f}')} / "
            f"{_f(r.get('success_rate_0999_after_s'), '{:.0f}')} | "
            f"{_f(r['fix_rate_after_first_fix'], '{:.2f}')} | "
            f"{_f(r.get('fixed_h95_m'))} / {_f(r.get('fixed_v95_m'))} | "
            f"{_f(r['h95_m'], '{:.2f}')} / {_f(r['v95_m'], '{:.2f}')} | "
            f"{_f(r.get('wrong_fix_longest_s', 0.0), '{:.2f}')} | "
            f"{_f(r['nees_mean'], '{:.2f}')} ({_f(r.get('fixed_nees_mean'), '{:.2f}')}) | "
            f"{r['replay_x_cpu']['ekf']:.0f} / {r['replay_x_cpu']['rtk']:.0f} |")
    c = s["epoch_cost_ms"] or {}
    lines += [
        "",
        f"Median time to first fix {_f(s['ttff_median_s'], '{:.0f}')} s "
        f"({s['fixed_runs']} of {s['runs']} runs fixed); fix rate after the first fix "
        f"{_f(s['fix_rate_after_first_fix_median'], '{:.2f}')}; while fixed, median H95 "
        f"{_f(s['fixed_h95_median_m'])} m / V95 {_f(s['fixed_v95_median_m'])} m; longest wrong "
        f"fix {s['wrong_fix_longest_s']:.2f} s.",
        "P_s: the bootstrapped success rate of the float ambiguities (Teunissen 1998), the "
        "estimator's own figure (no truth), median "
        f"{_f(s['success_rate_at_30s_median'], '{:.2f}')} 30 s after the first carrier; it "
        f"reaches 0.999 after {_f(s['success_rate_0999_after_s_median'], '{:.0f}')} s (median): "
        "no fix at the 0.999 gate can come earlier.",
        f"RTK epoch (fuse_gnss, CPU time) p50 {_f(c.get('p50'), '{:.2f}')} ms, p99 "
        f"{_f(c.get('p99'), '{:.2f}')} ms; replay speed (simulated s per CPU s, median) ekf "
        f"{_f(s['replay_x_cpu_median']['ekf'], '{:.0f}')}x, rtk "
        f"{_f(s['replay_x_cpu_median']['rtk'], '{:.0f}')}x.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
