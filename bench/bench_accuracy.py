"""The README's accuracy table, regenerated: `approach` (modern, seed 7) and a Monte Carlo over
seeds of `approach` (modern) and of the half-doublet (thesis-1994), whole bench in fast mode.

    python bench/bench_accuracy.py                 # 20 seeds each (about 25 min on 2 cores)
    python bench/bench_accuracy.py --runs 4        # a quick look
    python bench/bench_accuracy.py --only approach-realtime --realtime 2   # realtime runs

``--realtime N``: N runs of `approach` (modern, seeds 11..) in realtime mode, one at a time
(a realtime bench takes ~0.75 of the 2 cores; two at once starve each other's timing), 4.4 min
each; kept in accuracy.json when not rerun.

Per estimator it reports: H95/V95 of seed 7 and the median and worst over seeds (3 NM to
touchdown on the approach, the whole evaluation window on the half-doublet), the Monte Carlo
average NEES against its chi-square 95 % bounds (Bar-Shalom et al. 2001, 5.4.2; computed by
``ground_station.campaign``), the fraction of samples within 3 sigma per axis, protection-level
availability and misleading counts when the nav CSV carries protection levels, and the alarms,
exclusions and resets raised in these nominal (fault-free) runs.  Writes
``bench/results/accuracy.md`` and ``accuracy.json``; the README's figures are copied from there.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from archytas.app.campaign import run_campaign

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
# nav events that are alarms in a nominal run (anything at WARNING or worse, and these kinds);
# protection levels above the alert limit are availability, counted apart: a true statement of
# what the system can do, not a detector's false alarm
ALARM_KINDS = ("sat_excluded", "integrity:", "wire:")
AVAILABILITY_KINDS = ("integrity:hpl_alarm", "integrity:vpl_alarm")
SEVERITY_WARNING = 4


def _alarms(run_dir: Path) -> tuple[list[str], list[str]]:
    """The nav computer's (alarm, availability) events of one run, as 'kind: text'."""
    rep = json.loads((run_dir / "reports" / "nav_computer.json").read_text())
    alarms, avail = [], []
    within: set[str] = set()  # the PL kinds that have been within their limit once
    for e in rep.get("events", []):
        kind = str(e.get("kind", ""))
        if kind.startswith("mode:init->"):
            continue  # the first fix
        if kind.startswith(AVAILABILITY_KINDS):
            base = kind.rsplit(":", 1)[0]
            if kind.endswith(":off"):
                within.add(base)
            elif base in within:  # above the limit after having been within it
                avail.append(f"{kind}: {e.get('text', '')}")
        elif e.get("severity", 7) <= SEVERITY_WARNING or kind.startswith(ALARM_KINDS):
            alarms.append(f"{kind}: {e.get('text', '')}")
    return alarms, avail


def _campaign(scenario: str, runs: int, jobs: int, seed: int, profile: str, out: Path,
              mode: str = "fast") -> dict:
    camp = run_campaign(scenario, runs, out, jobs, {"seed": seed, "gnss.profile": profile},
                        progress=True,
                        sweep={"set": {"mode": mode}} if mode != "fast" else None)
    per_run = []
    for r in camp["results"]:
        if not r["ok"]:
            continue
        d = Path(r["run_dir"])
        rep = json.loads((d / "report.json").read_text())
        nav = rep.get("navigation") or {}
        alarms, avail = _alarms(d)
        per_run.append({
            "seed": r["seed"],
            "wall_s": rep.get("wall_s"),
            "alarms": alarms,
            "availability_alarms": avail,
            "estimators": {n: {
                "h95_m": e.get("horizontal_95_m"), "v95_m": e.get("vertical_95_m"),
                "nees_mean": (e.get("nees") or {}).get("mean"),
                "within_3sigma_enu": e.get("within_3sigma_fraction_enu"),
                "samples": e.get("samples"),
                "integrity": e.get("integrity"),
            } for n, e in nav.items() if e.get("samples")},
        })
    return {"scenario": scenario, "profile": profile, "mode": mode, "runs": runs,
            "seeds": camp["seeds"],
            "failed": camp["failed"], "failures": camp["failures"], "wall_s": camp["wall_s"],
            "anees": {n: a.get("nees") for n, a in camp["estimators"].items()},
            "per_run": per_run}


def _summary(c: dict) -> dict:
    names = sorted({n for r in c["per_run"] for n in r["estimators"]})
    out = {}
    for n in names:
        rows = [r["estimators"][n] for r in c["per_run"] if n in r["estimators"]]
        h = [x["h95_m"] for x in rows]
        v = [x["v95_m"] for x in rows]
        w3 = [min(x["within_3sigma_enu"]) for x in rows if x["within_3sigma_enu"]]
        # the criterion, ">= 99 % of samples within 3 sigma per axis": samples pooled
        # over the campaign, per axis (a run's errors are dominated by its correlated part,
        # one draw per run, so one run's own fraction is no sample of 99 %)
        pw = [(x["within_3sigma_enu"], x["samples"]) for x in rows
              if x["within_3sigma_enu"] and x.get("samples")]
        n_all = sum(n for _, n in pw)
        pooled = [sum(f[k] * n for f, n in pw) / n_all for k in range(3)] if n_all else None
        a = c["anees"].get(n) or {}
        s = {"runs": len(rows), "h95_median_m": statistics.median(h), "h95_worst_m": max(h),
             "v95_median_m": statistics.median(v), "v95_worst_m": max(v),
             "anees": a.get("mean"), "anees_bounds_95": a.get("bounds_95"),
             "anees_times_inside": a.get("fraction_of_times_within_bounds"),
             "within_3sigma_worst_axis_min": min(w3) if w3 else None,
             "within_3sigma_pooled_enu": pooled}
        integ = [x["integrity"] for x in rows if x.get("integrity")]
        if integ:
            s["integrity"] = {
                ax: {"availability_min": min(i[ax]["availability"] for i in integ),
                     "availability_median": statistics.median(i[ax]["availability"] for i in integ),
                     "misleading": sum(i[ax]["misleading"] for i in integ),
                     "hazardously_misleading": sum(i[ax]["hazardously_misleading"] for i in integ),
                     "samples": sum(i[ax]["samples"] for i in integ)}
                for ax in ("horizontal", "vertical") if all(ax in i for i in integ)}
            s["operation"] = integ[0].get("operation")
            # a run's median PL per axis (integrity_summary's pl_median_m), median over runs
            s["pl_median_m"] = {
                f"{k}_median_m": statistics.median(i[ax]["pl_median_m"] for i in integ)
                for k, ax in (("hpl", "horizontal"), ("vpl", "vertical"))
                if all(i.get(ax, {}).get("pl_median_m") is not None for i in integ)}
        out[n] = s
    out["_alarms"] = {r["seed"]: r["alarms"] for r in c["per_run"] if r["alarms"]}
    out["_availability_alarms"] = {r["seed"]: len(r["availability_alarms"])
                                   for r in c["per_run"] if r["availability_alarms"]}
    return out


def _fmt(v, nd=2) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _markdown(res: dict) -> str:
    L = ["# Accuracy and consistency (bench/bench_accuracy.py)", ""]
    for _key, c in res.items():
        s = c["summary"]
        L += [f"## {c['scenario']} ({c['profile']}"
              + (f", {c['mode']} mode" if c.get("mode", "fast") != "fast" else "")
              + f"), {len(c['per_run'])} of {c['runs']} seeds "
              f"({c['seeds'][0]}..{c['seeds'][-1]}), wall {c['wall_s']:.0f} s"
              + (f" (a run's median {statistics.median(w):.0f} s)"
                 if (w := [r["wall_s"] for r in c["per_run"] if r.get("wall_s")]) else ""),
              "",
              f"| estimator | H95 seed {int(c['seeds'][0])} [m] "
              f"| V95 seed {int(c['seeds'][0])} [m] | H95 median / worst [m] | "
              "V95 median / worst [m] | ANEES (95 % bounds) | in 3σ, worst axis of the worst run | "
              "in 3σ, samples of all runs (E / N / U) |",
              "|---|---|---|---|---|---|---|---|"]
        first = c["per_run"][0]["estimators"] if c["per_run"] else {}
        for n, x in s.items():
            if n.startswith("_"):
                continue
            f0 = first.get(n, {})
            b = x["anees_bounds_95"]
            L.append(f"| {n} | {_fmt(f0.get('h95_m'))} | {_fmt(f0.get('v95_m'))} | "
                     f"{_fmt(x['h95_median_m'])} / {_fmt(x['h95_worst_m'])} | "
                     f"{_fmt(x['v95_median_m'])} / {_fmt(x['v95_worst_m'])} | "
                     f"{_fmt(x['anees'])} ({_fmt(b[0]) if b else 'n/a'}, "
                     f"{_fmt(b[1]) if b else 'n/a'}) | "
                     f"{_fmt(x['within_3sigma_worst_axis_min'], 3)} | "
                     + (" / ".join(_fmt(v, 3) for v in x["within_3sigma_pooled_enu"])
                        if x.get("within_3sigma_pooled_enu") else "n/a") + " |")
        rows_i = [(n, x) for n, x in s.items() if not n.startswith("_") and x.get("integrity")]
        if rows_i:
            op = rows_i[0][1].get("operation")
            L += ["", f"Integrity against {op} (PL = max(snapshot RAIM, filter); samples in the "
                      "window, all seeds):", "",
                  "| estimator | HPL median [m] | VPL median [m] | H availability min / median | "
                  "V availability min / median | misleading H / V | hazardously misleading H / V |",
                  "|---|---|---|---|---|---|---|"]
            for n, x in rows_i:
                i, pm = x["integrity"], x.get("pl_median_m", {})
                h, v = i.get("horizontal", {}), i.get("vertical", {})
                L.append(f"| {n} | {_fmt(pm.get('hpl_median_m'))} | "
                         f"{_fmt(pm.get('vpl_median_m'))} | "
                         f"{_fmt(h.get('availability_min'), 3)} / "
                         f"{_fmt(h.get('availability_median'), 3)} | "
                         f"{_fmt(v.get('availability_min'), 3)} / "
                         f"{_fmt(v.get('availability_median'), 3)} | "
                         f"{h.get('misleading')} / {v.get('misleading')} | "
                         f"{h.get('hazardously_misleading')} / {v.get('hazardously_misleading')} |")
        al = s["_alarms"]
        L += ["", f"Nominal runs with an alarm, exclusion or reset (fault detectors): {len(al)} "
                  f"of {len(c['per_run'])}."]
        for seed, a in al.items():
            L.append(f"- seed {seed}: " + "; ".join(a[:5]) + (" ..." if len(a) > 5 else ""))
        av = s["_availability_alarms"]
        L += ["", f"Runs whose protection level went above its limit after first being within "
                  f"it (availability alarms): {len(av)} of {len(c['per_run'])}"
                  + (" (" + ", ".join(f"seed {k}: {v}" for k, v in av.items()) + ")" if av else "")
                  + "."]
        L.append("")
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--only", choices=("approach", "half-doublet", "approach-realtime"),
                   default=None)
    p.add_argument("--realtime", type=int, default=0,
                   help="runs of approach in realtime mode, one at a time (default: none)")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    work = a.out / "accuracy-runs"
    # (key, scenario, base seed, profile, mode, runs, jobs)
    plan = [("approach", "approach", 7, "modern", "fast", a.runs, a.jobs),
            ("half-doublet", "half-doublet", 1994, "thesis-1994", "fast", a.runs, a.jobs),
            ("approach-realtime", "approach", 11, "modern", "realtime", a.realtime, 1)]
    res = {}
    if (a.out / "accuracy.json").exists():  # what is not rerun is kept
        rerun = {k for k, *_ in plan if (a.only is None or k == a.only)}
        rerun = {k for k in rerun if k != "approach-realtime" or a.realtime > 0}
        res = {k: v for k, v in json.loads((a.out / "accuracy.json").read_text()).items()
               if k.split("/")[0] not in rerun}
    for key, scen, seed, prof, mode, runs, jobs in plan:
        if (a.only and key != a.only) or runs <= 0:
            continue
        c = _campaign(scen, runs, jobs, seed, prof, work / f"{key}-{prof}", mode)
        c["summary"] = _summary(c)
        res[f"{key}/{prof}"] = c
    (a.out / "accuracy.json").write_text(json.dumps(res, indent=2, default=float))
    md = _markdown(res)
    (a.out / "accuracy.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
