"""Evaluation of a run folder against truth: ``evaluate_run(run_dir) -> dict``.

Each ``nav_<estimator>.csv`` is aligned with ``truth.csv`` by GPS time (truth linearly
interpolated at the nav output times; nav samples outside the truth span are dropped) in the
tangent plane of the scenario origin (``RUN/scenario.toml``).  Per estimator: mean and sigma of
the x (E), y (N), z (U) errors (seed Table 4.2), horizontal and vertical 95 % navigation system
error next to the ICAO requirements (``metrics.REQUIREMENTS``), accuracy as the time the true
error stays under each requirement's alert limits, integrity as the nav computer's protection
levels against its true error (a Stanford diagram per estimator: nominal, misleading,
hazardously misleading and unavailable counts, for the scenario's ``[nav] operation``), 3-D
position NEES when the nav output carries its covariance, the share of errors inside the nav
computer's own +/-3 sigma, and an innovation summary.  Approach runs are evaluated from 3 NM
before the threshold to touchdown (the whole run is given too).

Writes ``RUN/reports/evaluation.json``, the PNG figures, ``RUN/report.md`` and a self-contained
``RUN/report.html`` (figures embedded).  ``python -m ground_station.evaluate RUNFOLDER`` prints
the tables in the seed's layout and the report path.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from archytas.contracts.integrity import alert_limits
from archytas.runio import write_atomic
from ground_station import metrics, plots, report, runio


def _innovation_summary(path: Path) -> dict | None:
    if not path.exists():
        return None
    c = runio.read_csv_columns(path)
    n = len(next(iter(c.values()))) if c else 0
    if n == 0:
        return {"records": 0}
    fused = c.get("fused", np.zeros(n)) > 0.5
    rejected = c.get("rejected", np.zeros(n)) > 0.5
    tr = c.get("test_ratio", np.full(n, np.nan)).astype(float)
    src = c.get("source")
    # pseudorange records ("pr:Gnn") apart from the Doppler velocity's ("dop:vE" ...)
    dop = (np.array([str(x).startswith("dop:") for x in src.tolist()]) if src is not None
           else np.zeros(n, bool))
    # and the rtk estimator's double-differenced carriers ("cp:Gnn")
    cp = (np.array([str(x).startswith("cp:") for x in src.tolist()]) if src is not None
          else np.zeros(n, bool))
    pr = ~dop & ~cp

    def ratios(m: np.ndarray) -> tuple[float | None, float | None]:
        x = tr[m]
        ok = np.isfinite(x)
        return (float(x[ok].mean()), float(x[ok].max())) if ok.any() else (None, None)

    mean_tr, max_tr = ratios(pr)
    out = {
        "records": int(pr.sum()),
        "fused": int((fused & pr).sum()),
        "rejected": int((rejected & pr).sum()),
        "mean_test_ratio": mean_tr,
        "max_test_ratio": max_tr,
    }
    if dop.any():
        d_mean, d_max = ratios(dop)
        out["doppler"] = {"records": int(dop.sum()), "fused": int((fused & dop).sum()),
                          "rejected": int((rejected & dop).sum()), "mean_test_ratio": d_mean,
                          "max_test_ratio": d_max}
    if cp.any():
        c_mean, c_max = ratios(cp)
        out["carrier"] = {"records": int(cp.sum()), "fused": int((fused & cp).sum()),
                          "rejected": int((rejected & cp).sum()), "mean_test_ratio": c_mean,
                          "max_test_ratio": c_max}
    # the seed's Table 3.1 layout, per satellite: mean and sigma of the pseudorange innovations
    inn = c.get("innovation")
    if src is not None and inn is not None:
        per: dict[str, dict] = {}
        for s in sorted({str(x) for x, d in zip(src.tolist(), pr, strict=True) if d}):
            m = (src == s) & fused
            if m.sum() >= 2:
                x = inn[m].astype(float)
                per[str(s)] = {"mean_m": float(x.mean()), "std_m": float(x.std(ddof=1)),
                               "n": int(m.sum())}
        out["per_source"] = per
    return out


def approach_window(geo: runio.Geometry, truth: runio.TruthTrack) -> tuple[float, float] | None:
    """From the first time truth is within 3 NM of the threshold to the first touchdown after."""
    rf = geo.runway_frame(truth.pos_enu_m)
    if geo.kind != "approach" or rf is None:
        return None
    dist = rf[0]
    inside = np.nonzero((dist <= metrics.THREE_NM_M) & ~truth.on_ground)[0]
    if inside.size == 0:
        return None
    i0 = inside[0]
    ground = np.nonzero(truth.on_ground[i0:])[0]
    i1 = i0 + ground[0] if ground.size else len(truth.gps_s) - 1
    return float(truth.gps_s[i0]), float(truth.gps_s[i1])


def _estimator(name: str, path: Path, run_dir: Path, geo: runio.Geometry,
               truth: runio.TruthTrack, window: tuple[float, float] | None, t0: float) -> dict:
    c = runio.read_csv_columns(path)
    if not c or "gps_s" not in c or len(c["gps_s"]) == 0:
        return {"samples": 0, "error": f"{path.name} is empty"}
    t = c["gps_s"]
    nav = runio.nav_enu(c, geo)
    ref, inside = runio.interp_truth(truth, t)
    keep = inside & np.isfinite(nav).all(axis=1)
    t, nav, ref = t[keep], nav[keep], ref[keep]
    err = metrics.position_errors_enu(nav, ref)
    sig_cols = ("sig_e_m", "sig_n_m", "sig_u_m")
    sig = (np.column_stack([c[k][keep] for k in sig_cols])
           if all(k in c for k in sig_cols) else None)
    if sig is not None and not np.isfinite(sig).any():
        sig = None
    sel = np.ones(len(t), bool) if window is None else (t >= window[0]) & (t <= window[1])
    out = metrics.error_summary(err[sel])
    out["window"] = ("3 NM to touchdown" if window is not None else "whole run")
    out["duration_s"] = float(t[sel][-1] - t[sel][0]) if sel.sum() > 1 else 0.0
    if window is not None:
        out["whole_run"] = metrics.error_summary(err)
    out["requirements"] = metrics.requirement_check(out["horizontal_95_m"], out["vertical_95_m"])
    # accuracy: the true error against the limits (what the nav computer could not know)
    out["accuracy_within_alert_limits"] = metrics.accuracy_within_alert_limits(t[sel], err[sel])
    pl_plot = None
    if "hpl_m" in c and "vpl_m" in c and not np.isnan(c["hpl_m"][keep][sel]).all():
        # integrity: the nav computer's protection levels against its true error
        al = alert_limits(geo.operation)
        hpl, vpl = c["hpl_m"][keep][sel], c["vpl_m"][keep][sel]
        out["integrity"] = {"operation": al.operation, "hal_m": al.hal_m, "val_m": al.val_m,
                            "source": al.source,
                            **metrics.integrity_summary(err[sel], hpl, vpl, al.hal_m, al.val_m)}
        for k in ("hpl_snapshot_m", "vpl_snapshot_m", "hpl_filter_m", "vpl_filter_m"):
            if k in c:
                v = c[k][keep][sel]
                fin = v[np.isfinite(v)]
                out["integrity"][f"{k[:-2]}_median_m"] = float(np.median(fin)) if fin.size else None
        pl_plot = plots.stanford_plot(run_dir / f"stanford_{name}.png", name,
                                      np.hypot(err[sel, 0], err[sel, 1]), hpl,
                                      np.abs(err[sel, 2]), vpl, al.hal_m, al.val_m, al.operation)
    nees_t = nees_q = None
    if sig is not None:
        covk = ("cov_en_m2", "cov_eu_m2", "cov_nu_m2")
        zeros = np.zeros(len(t))
        cov = metrics.covariance_enu(sig[:, 0], sig[:, 1], sig[:, 2],
                                     *[c[k][keep] if k in c else zeros for k in covk])
        good = sel & np.isfinite(sig).all(axis=1) & (sig > 0).all(axis=1)
        if good.any():
            out["nees"] = metrics.nees_summary(err[good], cov[good])
            out["within_3sigma_fraction_enu"] = metrics.within_3sigma_fraction(err[good], sig[good])
            nees_t, nees_q = t[good] - t0, metrics.nees(err[good], cov[good])
    for k in ("n_sats_used", "n_sats_excluded"):
        if k in c:
            v = c[k][keep][sel]
            out[f"{k}_mean"] = float(np.nanmean(v)) if np.isfinite(v).any() else None
    if "flags" in c:
        flags = {f for s in c["flags"][keep].tolist() for f in str(s).split("|") if f}
        out["flags_seen"] = sorted(flags)
    inn = _innovation_summary(run_dir / f"innovations_{name}.csv")
    if inn is not None:
        out["innovations"] = inn
    w = None if window is None else (window[0] - t0, window[1] - t0)
    out["plots"] = {"error": plots.error_plot(run_dir / f"error_{name}.png", name, t - t0, err,
                                              sig, w)}
    if pl_plot is not None:
        out["plots"]["stanford"] = pl_plot
    out["_series"] = {"t": t, "nav": nav, "nees": (nees_t, nees_q),
                      "sats": (t - t0, c.get("n_sats_used", np.full(len(keep), np.nan))[keep],
                               c.get("n_sats_excluded", np.full(len(keep), np.nan))[keep])}
    return out


def tables(estimators: dict[str, dict]) -> dict:
    """Table 4.2 (mean/sigma per axis) and the accuracy table, as plain data."""
    rows = []
    for name, e in estimators.items():
        pe = e.get("position_error_enu_m")
        if pe is None:
            continue
        rows.append({"label": f"mu {name}", "values": pe["mean"]})
        rows.append({"label": f"sigma {name}", "values": pe["std"]})
    acc = []
    for name, e in estimators.items():
        if "horizontal_95_m" not in e:
            continue
        acc.append({
            "estimator": name, "window": e.get("window"),
            "horizontal_95_m": e["horizontal_95_m"], "vertical_95_m": e["vertical_95_m"],
            **{f"meets_{k}": v["meets"] for k, v in e["requirements"].items()},
            "nees_mean": (e.get("nees") or {}).get("mean"),
        })
    integ = []
    for name, e in estimators.items():
        it = e.get("integrity")
        if it is None:
            continue
        for axis in ("horizontal", "vertical"):
            a = it[axis]
            integ.append({"estimator": name, "operation": it["operation"], "axis": axis,
                          **{k: a[k] for k in ("alert_limit_m", "samples", "nominal",
                                               "misleading", "hazardously_misleading",
                                               "unavailable", "availability", "pl_median_m",
                                               "pl_max_m")}})
    t31 = {name: e["innovations"]["per_source"] for name, e in estimators.items()
           if "per_source" in (e.get("innovations") or {})}
    return {"table_4_2": {"columns": ["X error [m]", "Y error [m]", "Z error [m]"],
                          "axes": "x = east, y = north, z = up (scenario tangent plane)",
                          "rows": rows},
            "accuracy": acc,
            "integrity": integ,
            "table_3_1_innovations": t31,
            "requirements": [vars(r) for r in metrics.REQUIREMENTS]}


def evaluate_run(run_dir: Path) -> dict:
    """Evaluate every estimator of a run folder; writes reports/evaluation.json, PNGs, report.md
    and report.html, and returns ``{"estimators": {name: {...}}, "tables": {...}, ...}``."""
    run_dir = Path(run_dir)
    geo = runio.load_geometry(run_dir)
    truth = runio.load_truth(run_dir, geo)
    if len(truth.gps_s) < 2:
        raise ValueError(f"{run_dir / 'truth.csv'} holds fewer than 2 samples")
    t0 = geo.start_gps_s if geo.start_gps_s <= truth.gps_s[0] + 1.0 else float(truth.gps_s[0])
    window = approach_window(geo, truth)
    ests: dict[str, dict] = {}
    for name, path in runio.nav_files(run_dir).items():
        ests[name] = _estimator(name, path, run_dir, geo, truth, window, t0)
    series = {n: e.pop("_series") for n, e in ests.items() if "_series" in e}
    figures: dict[str, str] = {}
    figures["track"] = plots.track_plot(run_dir / "track.png", truth.pos_enu_m,
                                        {n: s["nav"] for n, s in series.items()},
                                        geo.runway_outline_enu())
    if geo.runway is not None:
        sel_t = (np.ones(len(truth.gps_s), bool) if window is None
                 else (truth.gps_s >= window[0] - 30.0) & (truth.gps_s <= window[1]))
        rf_t = tuple(a[sel_t] for a in geo.runway_frame(truth.pos_enu_m))
        navs_rf = {}
        for n, s in series.items():
            m = (np.ones(len(s["t"]), bool) if window is None
                 else (s["t"] >= window[0] - 30.0) & (s["t"] <= window[1]))
            navs_rf[n] = geo.runway_frame(s["nav"][m])
        from archytas.scenario import REFERENCE_DATUM_HEIGHT_M

        figures["glidepath"] = plots.glidepath_plot(run_dir / "glidepath.png", geo.glide_path_deg,
                                                    rf_t, navs_rf, REFERENCE_DATUM_HEIGHT_M)
    gnss = {"rover": runio.gnss_from_ubx(run_dir / "rover.ubx", geo.start_gps_s),
            "base": runio.rtcm_summary(run_dir / "base.rtcm3")}
    ser = (gnss["rover"] or {}).get("series")
    sats = {n: s["sats"] for n, s in series.items() if np.isfinite(s["sats"][1]).any()}
    if ser is not None or sats:
        ts = np.asarray(ser["gps_s"]) - t0 if ser is not None else np.zeros(0)
        figures["gnss"] = plots.gnss_plot(run_dir / "gnss.png", ts, ser, sats)
    nees_curves = {n: s["nees"] for n, s in series.items() if s["nees"][0] is not None}
    if nees_curves:
        figures["nees"] = plots.nees_plot(run_dir / "nees.png", nees_curves,
                                          (0.2158, 9.348))  # chi2(3) 2.5 % / 97.5 %
    if ser is not None:  # a compact summary in the json, the series stays in the plot
        arr = {k: np.asarray(v, float) for k, v in ser.items()}
        gnss["rover"]["summary"] = {
            "epochs": len(arr["gps_s"]),
            "in_view_min": float(np.nanmin(arr["in_view"])) if np.isfinite(arr["in_view"]).any() else None,
            "in_view_max": float(np.nanmax(arr["in_view"])) if np.isfinite(arr["in_view"]).any() else None,
            "pdop_mean": float(np.nanmean(arr["pDOP"])) if np.isfinite(arr["pDOP"]).any() else None,
        }
        gnss["rover"].pop("series")
    result = {
        "estimators": ests,
        "tables": tables(ests),
        "evaluation_window": ({"kind": "3 NM to touchdown", "start_s": window[0] - t0,
                               "end_s": window[1] - t0} if window else {"kind": "whole run"}),
        "gnss": gnss,
        "figures": figures,
    }
    md, html = report.write_reports(run_dir, result)
    result["report_md"], result["report_html"] = str(md), str(html)
    out = run_dir / "reports" / "evaluation.json"
    write_atomic(out, json.dumps(result, indent=2, sort_keys=True, default=_json_default))
    return json.loads(json.dumps(result, default=_json_default))


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.bool_,)):
        return bool(o)
    return str(o)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="archytas report", description="evaluate a run folder")
    p.add_argument("run_dir", type=Path)
    a = p.parse_args(argv)
    if not (a.run_dir / "scenario.toml").exists() or not (a.run_dir / "truth.csv").exists():
        print(f"error: {a.run_dir} is not a run folder (needs scenario.toml and truth.csv)",
              file=sys.stderr)
        return 2
    res = evaluate_run(a.run_dir)
    print(report.text_tables(res))
    print(f"report: {res['report_html']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
