"""The campaign's aggregates and report (``campaign.json``, ``campaign.md``, PNGs).

Per cell and estimator, from the runs' results (``campaign_worker.run_task``):

- accuracy: the per-run horizontal/vertical 95 % figures (mean, worst) and the pooled mean and
  sigma of the per-axis errors (seed Table 4.2 layout; law of total variance);
- consistency: the Monte Carlo average NEES (ANEES).  At each output time k the position NEES of
  the N runs is averaged; for a consistent filter N * mean ~ chi2(3N), so the mean must lie
  within ``metrics.chi2_mean_bounds(3, N)`` at about 95 % of the times (Bar-Shalom et al. 5.4.2;
  for 11 states and 50 runs the interval is [9.74, 12.34]);
- the distribution of H95/V95 over seeds (``campaign_h95_v95.png``);
- an aggregated Stanford diagram: the runs' error-vs-protection-level histograms summed
  (``campaign_stanford_<est>.png``);
- for a sweep, heat maps of the per-cell figures over the swept keys (``campaign_heat_*.png``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ground_station import metrics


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


def _pooled(per: list[dict]) -> dict:
    means = np.array([e["position_error_enu_m"]["mean"] for e in per], float)
    stds = np.array([e["position_error_enu_m"]["std"] for e in per], float)
    ns = np.array([e["samples"] for e in per], float)
    # pooled mean and sigma from per-run (n, mean, std): law of total variance
    pm = (ns[:, None] * means).sum(0) / ns.sum()
    pvar = (((ns[:, None] - 1) * stds**2).sum(0) + (ns[:, None] * (means - pm) ** 2).sum(0)) / (
        ns.sum() - 1)
    return {"mean": pm.tolist(), "std": np.sqrt(pvar).tolist()}


def aggregate(results: list[dict], out_dir: Path, tag: str = "") -> dict[str, dict]:
    """Per estimator over ``results`` (one cell's successful runs)."""
    ests = sorted({e for r in results for e in (r.get("navigation") or {})})
    agg: dict[str, dict] = {}
    for name in ests:
        rs = [r for r in results if (r["navigation"].get(name) or {}).get("samples")]
        if not rs:
            continue
        per = [r["navigation"][name] for r in rs]
        h95 = np.array([e["horizontal_95_m"] for e in per], float)
        v95 = np.array([e["vertical_95_m"] for e in per], float)
        a: dict[str, Any] = {
            "runs": len(per),
            "seeds": [r["seed"] for r in rs],
            "position_error_enu_m": _pooled(per),
            "horizontal_95_m": {"mean": float(h95.mean()), "max": float(h95.max()),
                                "min": float(h95.min()), "median": float(np.median(h95)),
                                "per_run": h95.tolist()},
            "vertical_95_m": {"mean": float(v95.mean()), "max": float(v95.max()),
                              "min": float(v95.min()), "median": float(np.median(v95)),
                              "per_run": v95.tolist()},
            "requirements_met_all_runs": {
                q.name: bool((h95 <= q.horizontal_95_m).all() and (v95 <= q.vertical_95_m).all())
                for q in metrics.REQUIREMENTS},
        }
        series = [(np.asarray(x["nees_t_s"]), np.asarray(x["nees"])) for r in rs
                  if (x := (r.get("extras") or {}).get(name, {})).get("nees")]
        if series:
            mc = monte_carlo_nees(series)
            t, avg = mc.pop("_t", None), mc.pop("_avg", None)
            a["nees"] = mc
            if t is not None and len(t):
                from ground_station import plots

                a["nees_plot"] = plots.nees_plot(
                    out_dir / f"campaign_nees{tag}_{name}.png",
                    {f"{name} (average of {len(series)})": (t, avg)}, tuple(mc["bounds_95"]))
        st = [x["stanford"] for r in rs
              if "stanford" in (x := (r.get("extras") or {}).get(name, {}))]
        if st:
            a["stanford"] = _stanford(st, out_dir / f"campaign_stanford{tag}_{name}.png", name)
        agg[name] = a
    return agg


def _regions(h: np.ndarray, bins_per_al: int) -> dict[str, int]:
    """Stanford regions of a summed histogram (counts[pl bin][error bin]); bin edges fall on the
    alert limit, so the regions are exact but for the error = PL diagonal's own bins, which are
    split by bin index (error bin > PL bin counts as error > PL)."""
    n = h.shape[0]
    ip, ie = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    avail = ip < bins_per_al
    over_al = ie >= bins_per_al
    over_pl = ie > ip
    return {"samples": int(h.sum()),
            "nominal": int(h[avail & ~over_pl].sum()),
            "misleading": int(h[avail & over_pl & ~over_al].sum()),
            "hazardously_misleading": int(h[avail & over_al].sum()),
            "unavailable": int(h[~avail].sum())}


def _stanford(hists: list[dict], path: Path, name: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    first = hists[0]
    k = first["bins_per_al"]
    out: dict[str, Any] = {"runs": len(hists), "operation": first["operation"]}
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, axis, al in ((axs[0], "horizontal", first["hal_m"]),
                         (axs[1], "vertical", first["val_m"])):
        h = np.sum([np.asarray(x[axis], np.int64) for x in hists], axis=0)
        out[axis] = _regions(h, k)
        n = h.shape[0]
        edges = np.arange(n + 1) * al / k
        if h.sum():
            im = ax.pcolormesh(edges, edges, np.ma.masked_equal(h.T, 0), norm=LogNorm(),
                               cmap="viridis")
            fig.colorbar(im, ax=ax, label="samples (all runs)")
        top = edges[-1]
        ax.plot([0, top], [0, top], "k-", lw=0.8, label="error = PL")
        ax.axvline(al, color="tab:red", lw=1.0, label=f"alert limit {al:g} m")
        ax.axhline(al, color="tab:red", lw=1.0, ls="--")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_xlabel(f"{axis} protection level [m] (last column: >= {top - al / k:g} m or "
                      "unavailable)")
        ax.set_ylabel(f"{axis} position error [m] (last row: >= {top - al / k:g} m)")
        r = out[axis]
        ax.set_title(f"MI {r['misleading']}, HMI {r['hazardously_misleading']}, "
                     f"unavailable {r['unavailable']} of {r['samples']}", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{name}: Stanford diagram of {len(hists)} runs ({first['operation']})")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    out["plot"] = path.name
    return out


def h95_v95_plot(cells: list[dict], path: Path) -> str | None:
    """The distribution of H95 and V95 over seeds: one box per cell and estimator."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [(f"{c['name']} {e}" if len(cells) > 1 else e, a)
              for c in cells for e, a in c["estimators"].items()]
    if not groups:
        return None
    fig, axs = plt.subplots(1, 2, figsize=(max(8, 0.9 * len(groups) + 4), 4))
    for ax, key, lab in ((axs[0], "horizontal_95_m", "H95 [m]"),
                         (axs[1], "vertical_95_m", "V95 [m]")):
        data = [a[key]["per_run"] for _, a in groups]
        ax.boxplot(data, showfliers=False)
        for i, d in enumerate(data, 1):
            ax.plot(np.full(len(d), i) + np.linspace(-0.1, 0.1, len(d)), d, "k.", ms=4)
        ax.set_xticks(range(1, len(groups) + 1), [g for g, _ in groups], rotation=30,
                      ha="right", fontsize=8)
        ax.set_ylabel(lab + " per seed")
        ax.grid(alpha=0.3)
    fig.suptitle("95 % horizontal and vertical error over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


HEAT_FIGURES = (
    ("v95_median_m", "median V95 [m]"),
    ("horizontal_max_m", "max horizontal error [m]"),
    ("hmi", "hazardously misleading samples (H+V)"),
    ("tta_median_s", "median time to alert [s]"),
)


def _heat_value(summary: dict, est: str, fig: str) -> float:
    e = summary["estimators"].get(est) or {}
    if fig == "hmi":
        v = [(e.get(ax) or {}).get("hazardously_misleading") for ax in ("horizontal", "vertical")]
        return float(sum(x for x in v if x is not None)) if any(x is not None for x in v) \
            else float("nan")
    if fig == "tta_median_s":
        v = summary["time_to_alert_s"]["median"]
    else:
        v = e.get(fig)
    return float("nan") if v is None else float(v)


def heat_maps(summaries: list[dict], grid: dict[str, list], out_dir: Path) -> list[str]:
    """For a grid of one or two keys: per estimator, one PNG of four heat maps (cells x figure);
    other sweeps are reported as tables only."""
    keys = list(grid)
    if not summaries or not 1 <= len(keys) <= 2:
        return []
    if any(set(s["params"]) != set(keys) for s in summaries):
        return []  # random keys too: no regular grid to draw
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = grid[keys[0]]
    ys = grid[keys[1]] if len(keys) == 2 else [None]
    ests = sorted({e for s in summaries for e in s["estimators"]})
    written = []
    for est in ests:
        fig, axs = plt.subplots(1, len(HEAT_FIGURES), figsize=(4.2 * len(HEAT_FIGURES), 3.8))
        for ax, (fk, lab) in zip(axs, HEAT_FIGURES, strict=True):
            m = np.full((len(ys), len(xs)), np.nan)
            for s in summaries:
                i = xs.index(s["params"][keys[0]])
                j = ys.index(s["params"][keys[1]]) if len(keys) == 2 else 0
                m[j, i] = _heat_value(s, est, fk)
            im = ax.imshow(m, origin="lower", aspect="auto", cmap="magma_r")
            for j in range(len(ys)):
                for i in range(len(xs)):
                    if np.isfinite(m[j, i]):
                        ax.text(i, j, f"{m[j, i]:.3g}", ha="center", va="center", fontsize=7,
                                color="tab:cyan")
            ax.set_xticks(range(len(xs)), [json.dumps(x) for x in xs], fontsize=7)
            ax.set_xlabel(keys[0], fontsize=8)
            ax.set_yticks(range(len(ys)), [json.dumps(y) if y is not None else "" for y in ys],
                          fontsize=7)
            if len(keys) == 2:
                ax.set_ylabel(keys[1], fontsize=8)
            ax.set_title(lab, fontsize=9)
            fig.colorbar(im, ax=ax)
        fig.suptitle(f"{est}: sweep over {' x '.join(keys)}")
        fig.tight_layout()
        p = out_dir / f"campaign_heat_{est}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p.name)
    return written


def _f(v: Any, nd: int = 2) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def markdown(c: dict) -> str:
    L = [f"# Monte Carlo campaign: {c['scenario']}, {len(c['cells'])} cell(s) x "
         f"{len(c['seeds'])} seeds", "",
         f"Seeds {c['seeds'][0]}..{c['seeds'][-1]}; {c['succeeded']} succeeded, "
         f"{c['failed']} failed, {len(c['skipped'])} already done (resumed); wall "
         f"{c['wall_s']:.1f} s on {c['workers']} Dask worker(s) ({c['scheduler']}).",
         f"Table: `campaign.parquet`, `campaign.csv` ({c['rows']} rows, one per run).", ""]
    if c.get("h95_v95_plot"):
        L += [f"![H95 and V95 over seeds]({c['h95_v95_plot']})", ""]
    for cell in c["cells"]:
        if len(c["cells"]) > 1:
            L += [f"## cell {cell['index']} ({cell['name']}): " + (", ".join(
                f"`{k}` = {json.dumps(v)}" for k, v in cell["params"].items()) or "base"), ""]
        for name, a in cell["estimators"].items():
            pe = a["position_error_enu_m"]
            h = "###" if len(c["cells"]) > 1 else "##"
            L += [f"{h} {name} ({a['runs']} runs)", "",
                  "| | X error [m] | Y error [m] | Z error [m] |", "|---|---|---|---|",
                  "| μ (pooled) | " + " | ".join(f"{v:.4f}" for v in pe["mean"]) + " |",
                  "| σ (pooled) | " + " | ".join(f"{v:.4f}" for v in pe["std"]) + " |", "",
                  f"Horizontal 95 %: mean {a['horizontal_95_m']['mean']:.2f} m, median "
                  f"{a['horizontal_95_m']['median']:.2f} m, worst "
                  f"{a['horizontal_95_m']['max']:.2f} m; vertical 95 %: mean "
                  f"{a['vertical_95_m']['mean']:.2f} m, median "
                  f"{a['vertical_95_m']['median']:.2f} m, worst "
                  f"{a['vertical_95_m']['max']:.2f} m.", "",
                  "Requirements met in every run: " + ", ".join(
                      f"{k} {'yes' if v else 'no'}"
                      for k, v in a["requirements_met_all_runs"].items()) + "."]
            n = a.get("nees")
            if n and n.get("mean") is not None:
                L += ["", f"Monte Carlo average NEES (3-D position, {n['runs']} runs): mean "
                          f"{n['mean']:.2f}; chi-square 95 % bounds [{n['bounds_95'][0]:.2f}, "
                          f"{n['bounds_95'][1]:.2f}]; inside at "
                          f"{100 * n['fraction_of_times_within_bounds']:.1f} % of "
                          f"{n['times']} times."]
                if a.get("nees_plot"):
                    L += ["", f"![NEES]({a['nees_plot']})"]
            s = a.get("stanford")
            if s:
                L += ["", f"Stanford diagram, all runs ({s['operation']}): horizontal "
                          f"{_regions_text(s['horizontal'])}; vertical "
                          f"{_regions_text(s['vertical'])}.", "", f"![Stanford]({s['plot']})"]
            L.append("")
    if len(c["cells"]) > 1 or c["summary"] and c["summary"][0]["time_to_alert_s"]["with_fault"]:
        L += ["## Per cell", "",
              "| cell | parameters | estimator | runs | H95 med / max [m] | V95 med / max [m] | "
              "max error H / V [m] | time to alert med / max [s] (alerted/faulted) | "
              "PL bounds error, min share H / V | MI H / V | HMI H / V |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in c["summary"]:
            t = s["time_to_alert_s"]
            par = ", ".join(f"{k}={json.dumps(v)}" for k, v in s["params"].items()) or "-"
            for est, e in s["estimators"].items():
                hh, vv = e["horizontal"], e["vertical"]
                L.append(
                    f"| {s['cell']} | {par} | {est} | {e['runs']} | {_f(e['h95_median_m'])} / "
                    f"{_f(e['h95_max_m'])} | {_f(e['v95_median_m'])} / {_f(e['v95_max_m'])} | "
                    f"{_f(e['horizontal_max_m'])} / {_f(e['vertical_max_m'])} | "
                    f"{_f(t['median'])} / {_f(t['max'])} ({t['alerted']}/{t['with_fault']}) | "
                    f"{_f(hh['pl_bounds_error_fraction_min'], 3)} / "
                    f"{_f(vv['pl_bounds_error_fraction_min'], 3)} | {hh['misleading']} / "
                    f"{vv['misleading']} | {hh['hazardously_misleading']} / "
                    f"{vv['hazardously_misleading']} |")
        L.append("")
        for p in c.get("heat_maps", []):
            L += [f"![heat map]({p})", ""]
    if c["failures"]:
        L += ["## Failed runs", ""] + [f"- {f['run_name']} (seed {f['seed']}): {f['error']}"
                                      for f in c["failures"]]
    return "\n".join(L) + "\n"


def _regions_text(r: dict) -> str:
    return (f"{r['samples']} samples: nominal {r['nominal']}, misleading {r['misleading']}, "
            f"hazardously misleading {r['hazardously_misleading']}, unavailable "
            f"{r['unavailable']}")
