"""Why the RTK first fix takes minutes: the float ambiguities of the ``rtk`` estimator against
truth, epoch by epoch, on recorded approaches (issue 13).

    python bench/bench_rtk_float.py [--runs-dir DIR] [--out DIR]

For every epoch the estimator resolves, the double-differenced (DD) float ambiguities a [cycles]
and their covariance Q are taken as the estimator hands them to ``ambiguity.resolve``; the bench
(never the navigation computer) forms the true DD from the truth antenna position,
((sd_i - sd_r) - (rho_i - rho_r)(truth)) / lambda, and reports:

* the float's Mahalanobis norm (a - a_true)' Q^-1 (a - a_true): chi-square with n degrees of
  freedom when Q is the float's real covariance (99.9 % quantile: 22.5 for n = 6), far above it
  when the float is biased beyond Q, i.e. its success rate is optimistic;
* the bootstrapped success rate of Q (the estimator's own, ``ambiguity.bootstrap_success_rate``)
  and the ratio test of the estimator;
* whether the ILS best integer (``ambiguity.ils``) is the true one, and what a validation on the
  success rate alone (ratio test dropped) would have fixed wrong.

Writes ``rtk_float.md`` / ``rtk_float.json`` into ``--out`` (default bench/results).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from archytas.gpstime import SECONDS_PER_WEEK
from ground_station import runio
from nav_computer.estimators.ekf.predict import N
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.estimators.rtk import estimator as rtk_estimator
from nav_computer.estimators.rtk.ambiguity import _reduce, bootstrap_success_rate, ils
from nav_computer.replay import replay

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
RUNS = OUT / "accuracy-runs" / "approach-modern"
ALPHA = 1e-3  # the consistency test's false-alarm probability (the estimator's WRONG_FIX_PFA)
PS_GATE = 0.999  # EstimatorConfig.rtk_min_success_rate
REPORT_AT_S = (10, 30, 60, 100, 130, 160, 200, 250)  # seconds after the first carrier


def _truth_antenna(run: Path):
    c = runio.read_csv_columns(run / "truth.csv")
    t = c["gps_week"] * SECONDS_PER_WEEK + c["gps_tow_s"]
    ant = np.column_stack([c[f"ant_pos_ecef_m_{a}"] for a in "xyz"])
    return lambda ts: np.array([np.interp(ts, t, ant[:, k]) for k in range(3)])


def _record(run: Path, out: Path) -> tuple[list[dict], float]:
    """Replay ``run`` with the ``rtk`` estimator, recording each resolved epoch's float."""
    ant_at = _truth_antenna(run)
    rec: list[dict] = []
    orig = rtk_estimator.RtkEstimator._resolve

    def _resolve(self, t, sats):
        index = {key[0]: k for k, key in enumerate(self._keys)}
        live = [s for s in sats if s.prn in index]
        if len(live) >= 2:
            el = np.array([s.elevation_rad for s in live])
            ref = int(np.argmax(el))  # the estimator's reference (estimator._resolve)
            others = [k for k in range(len(live)) if k != ref]
            rows = np.zeros((len(others), self.p.shape[0]))
            for i, k in enumerate(others):
                rows[i, N + index[live[k].prn]] = 1.0
                rows[i, N + index[live[ref].prn]] = -1.0
            amb = np.array([self._amb_m[index[s.prn]] for s in live])
            q = rows @ self.p @ rows.T / L1_WAVELENGTH_M**2
            ta = ant_at(t)
            rho = np.array([np.linalg.norm(s.sat_pos_ecef_m - ta) for s in live])
            sd = np.array([s.carrier_sd_m for s in live])
            rec.append({"t": t, "a": (amb[others] - amb[ref]) / L1_WAVELENGTH_M,
                        "q": 0.5 * (q + q.T),
                        "true": ((sd[others] - sd[ref]) - (rho[others] - rho[ref]))
                        / L1_WAVELENGTH_M})
        orig(self, t, sats)
        if rec and rec[-1]["t"] == t:
            rec[-1]["state"], rec[-1]["ratio"] = self.history[-1][1], self.history[-1][3]

    rtk_estimator.RtkEstimator._resolve = _resolve  # type: ignore[method-assign]
    try:
        nc = replay(run, "rtk", out)
    finally:
        rtk_estimator.RtkEstimator._resolve = orig  # type: ignore[method-assign]
    start = nc.start_gps_s
    nc.close()
    return rec, start


def _nearest(epochs: list[dict], s: float) -> dict:
    return min(epochs, key=lambda x: abs(x["t_after_first_carrier_s"] - s))


def _analyse(rec: list[dict], start: float) -> dict:
    t0 = rec[0]["t"]
    epochs = []
    for r in rec:
        e = r["a"] - r["true"]
        _, _, d, _ = _reduce(r["q"])
        best = ils(r["a"], r["q"], 1)[0][0]
        epochs.append({
            "t_after_first_carrier_s": round(r["t"] - t0, 1),
            "n": int(e.size),
            "mahalanobis": float(e @ np.linalg.solve(r["q"], e)),
            "chi2_999": float(chi2.ppf(1.0 - ALPHA, e.size)),
            "success_rate": bootstrap_success_rate(d),
            "ratio": r.get("ratio"),
            "state": r.get("state"),
            "ils_best_correct": bool(np.array_equal(best, np.round(r["true"]).astype(int))),
        })
    gate = [x for x in epochs if x["success_rate"] >= PS_GATE]
    fixed = [x for x in epochs if x["state"] == "fixed"]
    first_inconsistent = next((x["t_after_first_carrier_s"] for x in epochs
                               if x["mahalanobis"] > x["chi2_999"]), None)
    return {
        "first_carrier_sim_s": round(t0 - start, 1),
        "at": {str(s): _nearest(epochs, s) for s in REPORT_AT_S},
        "first_inconsistent_s": first_inconsistent,
        "inconsistent_fraction": float(np.mean([x["mahalanobis"] > x["chi2_999"]
                                                for x in epochs])),
        "ps_gate_first_s": gate[0]["t_after_first_carrier_s"] if gate else None,
        "ps_gate_epochs": len(gate),
        "ps_gate_wrong_epochs": sum(1 for x in gate if not x["ils_best_correct"]),
        "fixed_epochs": len(fixed),
        "fixed_wrong_epochs": sum(1 for x in fixed if not x["ils_best_correct"]),
    }


def _markdown(res: dict[str, dict]) -> str:
    lines = ["# RTK float ambiguities against truth (`python bench/bench_rtk_float.py`)", "",
             "Per run, at t seconds after the first carrier: Mahalanobis norm of the DD float "
             "error (chi-square, 6 DDs: 99.9 % = 22.5) / bootstrapped success rate P_s / "
             "estimator's ratio.", "",
             "| run | " + " | ".join(f"{s} s" for s in REPORT_AT_S) + " |",
             "| --- |" + " --- |" * len(REPORT_AT_S)]
    for run, r in res.items():
        cells = []
        for s in REPORT_AT_S:
            x = r["at"][str(s)]
            ratio = "-" if x["ratio"] is None else f"{x['ratio']:.1f}"
            cells.append(f"{x['mahalanobis']:.0f} / {x['success_rate']:.3f} / {ratio}")
        lines.append(f"| {run} | " + " | ".join(cells) + " |")
    lines += ["", "| run | float inconsistent from [s] (fraction of epochs) | P_s >= 0.999 "
              "from [s] | epochs P_s >= 0.999: ILS best wrong / all | fixed epochs: wrong / all |",
              "| --- | --- | --- | --- | --- |"]
    for run, r in res.items():
        lines.append(f"| {run} | {r['first_inconsistent_s']} ({r['inconsistent_fraction']:.2f}) "
                     f"| {r['ps_gate_first_s']} | {r['ps_gate_wrong_epochs']} / "
                     f"{r['ps_gate_epochs']} | {r['fixed_wrong_epochs']} / {r['fixed_epochs']} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs-dir", type=Path, default=RUNS)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args(argv)
    runs = sorted(d for d in a.runs_dir.glob("run-*") if (d / "rover.ubx").exists())
    if not runs:
        raise SystemExit(f"no run folders under {a.runs_dir}")
    res = {}
    for run in runs:
        with tempfile.TemporaryDirectory() as tmp:
            rec, start = _record(run, Path(tmp))
        res[run.name] = _analyse(rec, start)
        print(run.name, json.dumps({k: v for k, v in res[run.name].items() if k != "at"}),
              flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "rtk_float.json").write_text(json.dumps(res, indent=1))
    (a.out / "rtk_float.md").write_text(_markdown(res))
    print((a.out / "rtk_float.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
