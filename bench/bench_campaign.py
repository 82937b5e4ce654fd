"""Campaign throughput: the same seeds run one after the other (``launcher.run`` in this process)
and as a campaign on a Dask LocalCluster of ``--workers`` worker processes; the ratio of
throughputs (runs per wall second) in one go, on the same machine at the same time of day.

    python -m bench.bench_campaign                      # 4 seeds of half-doublet, 20 s, 2 workers
    python -m bench.bench_campaign --runs 6 --duration 30 --workers 2

The cluster's start (a few seconds) is timed apart and not counted in the campaign's wall time:
it is paid once per campaign, however many runs.  Writes ``bench/results/campaign.md`` and
``campaign.json``.  Nothing is asserted: a shared machine's load moves the figure.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"


def _bench_cores(folder: Path, wall_s: float) -> float:
    """Sum of the node processes' CPU seconds (each run's report.json ``cpu_s``) / wall."""
    cpu = 0.0
    for rep in folder.glob("*/report.json"):
        cpu += sum((json.loads(rep.read_text()).get("cpu_s") or {}).values())
    return round(cpu / wall_s, 2) if wall_s > 0 else float("nan")


def _cores_while_running(folder: Path) -> float:
    """Mean over runs of the nodes' CPU seconds / the run's own wall time (report.json)."""
    vals = []
    for rep in folder.glob("*/report.json"):
        r = json.loads(rep.read_text())
        if r.get("wall_s"):
            vals.append(sum((r.get("cpu_s") or {}).values()) / r["wall_s"])
    return round(sum(vals) / len(vals), 2) if vals else float("nan")


def main(argv: list[str] | None = None) -> int:
    from archytas.app import campaign, launcher
    from archytas.app.campaign_plan import build_plan

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="half-doublet")
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=1994)
    p.add_argument("--work", type=Path, default=None, help="scratch folder (default: a temp dir)")
    a = p.parse_args(argv)
    ov = {"duration_s": a.duration, "seed": a.seed}
    sweep = {"set": {"nav.replays": []}}  # the live estimator only: the bench, not the replays
    plan = build_plan(a.scenario, a.runs, ov, sweep)
    work = a.work or Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    work.mkdir(parents=True, exist_ok=True)
    cell = work / "cell.toml"
    cell.write_text(plan.cells[0].scenario_toml)
    load0 = os.getloadavg()

    t0 = time.monotonic()
    for t in plan.tasks:
        launcher.run(str(cell), work / "seq" / t.run_name, {"seed": t.seed, "mode": "fast"},
                     progress=False)
    seq_s = time.monotonic() - t0

    t0 = time.monotonic()
    client, cluster = campaign.open_client(None, a.workers, retries=1, dashboard=None)
    start_s = time.monotonic() - t0
    try:
        t0 = time.monotonic()
        c = campaign.run_campaign(a.scenario, a.runs, work / "dask", overrides=ov, sweep=sweep,
                                  client=client, progress=False)
        par_s = time.monotonic() - t0
    finally:
        client.close()
        cluster.close()
    seq_cores = _bench_cores(work / "seq", seq_s)
    one = _cores_while_running(work / "seq")
    par_cores = _bench_cores(work / "dask", par_s)
    res = {"scenario": a.scenario, "runs": a.runs, "duration_s": a.duration,
           "workers": a.workers, "cpus": os.cpu_count(), "sequential_wall_s": round(seq_s, 1),
           "campaign_wall_s": round(par_s, 1), "cluster_start_s": round(start_s, 1),
           "succeeded": c["succeeded"], "throughput_ratio": round(seq_s / par_s, 2),
           "bench_cpu_cores_sequential": seq_cores, "bench_cpu_cores_campaign": par_cores,
           "one_bench_cores_while_running": one,
           "loadavg_before": [round(x, 2) for x in load0],
           "loadavg_after": [round(x, 2) for x in os.getloadavg()]}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "campaign.json").write_text(json.dumps(res, indent=2))
    (OUT / "campaign.md").write_text(
        "# Campaign throughput (bench/bench_campaign.py)\n\n"
        f"{a.runs} seeds of `{a.scenario}`, {a.duration:g} s each, no replays, on "
        f"{os.cpu_count()} CPUs (1-min load average {load0[0]:.1f} before, "
        f"{res['loadavg_after'][0]:.1f} after: the machine is shared).\n\n"
        "| | wall [s] | runs / min |\n|---|---|---|\n"
        f"| sequential (`launcher.run` x {a.runs}) | {seq_s:.1f} | {60 * a.runs / seq_s:.2f} |\n"
        f"| campaign, LocalCluster of {a.workers} worker processes | {par_s:.1f} | "
        f"{60 * a.runs / par_s:.2f} |\n\n"
        f"Throughput ratio {res['throughput_ratio']:.2f}x (cluster start {start_s:.1f} s, paid "
        "once per campaign, not counted).\n\n"
        "CPU the benches' node processes got (their user+system seconds over the wall time): "
        f"{seq_cores} cores sequentially, {par_cores} cores as a campaign.  One bench alone "
        f"used {one:.2f} cores while it ran (its nodes' CPU over its own wall time), so "
        f"{a.workers} at once can gain at most about {os.cpu_count() / one:.2f}x on "
        f"{os.cpu_count()} otherwise idle cores.\n")
    print(json.dumps(res, indent=2))
    return 0 if c["succeeded"] == a.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
