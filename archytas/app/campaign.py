"""Monte Carlo campaigns and parameter sweeps on Dask distributed (``archytas campaign``).

``run_campaign`` resolves and validates the plan (``campaign_plan.build_plan``: cells x seeds;
a bad scenario, key or value is refused before anything is submitted), then runs every run not
already done as one Dask task (``campaign_worker.run_task``: the whole bench through the
launcher on leased loopback ports, into ``<out>/<cell>-s<seed>/``):

- scheduler: an embedded ``LocalCluster`` on 127.0.0.1 by default, one worker *process* per CPU
  with one thread each (a run is eight processes of its own; threads would only share one GIL
  for the launcher's loop), or ``scheduler="tcp://HOST:8786"`` for a running cluster;
- a task that raises is retried ``retries`` times (Dask ``retries``); a task whose worker dies is
  rescheduled by the scheduler up to ``distributed.scheduler.allowed-failures`` times (set to
  ``retries`` for the embedded cluster); a run that still fails is reported and the others go on;
- resumable: a run folder with a complete result for the same cell scenario and seed is read
  back, not rerun; a run folder holding a *different* scenario under the same name is refused;
- afterwards: ``campaign.parquet`` / ``campaign.csv`` (one row per run, every figure;
  ``campaign_table``), ``campaign.json``, ``campaign.md`` and PNGs (``campaign_report``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import uuid
from pathlib import Path
from typing import Any

from archytas.app import campaign_report, campaign_table
from archytas.app.campaign_plan import (
    Plan,
    Task,
    build_plan,
    load_sweep_file,
    merge_sweeps,
    sweep_from_args,
)
from archytas.app.campaign_store import Store
from archytas.app.campaign_worker import RESULT_FILE, is_complete, reap_orphans, run_task
from archytas.runio import write_atomic
from archytas.scenario import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_DASHBOARD = "127.0.0.1:8787"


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
            end = "\n" if self.done == self.total or not sys.stderr.isatty() else ""
            sys.stderr.write(f"\rcampaign [{'#' * k}{'.' * (w - k)}] {self.done}/{self.total}"
                             f" failed {self.failed}  {time.monotonic() - self.t0:.0f} s{end}")
            sys.stderr.flush()


def check_scheduler(address: str) -> str:
    """``tcp://HOST:PORT`` (or ``tls://``, ``inproc://``), refused otherwise."""
    proto, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or proto not in ("tcp", "tls", "inproc") or (
            proto != "inproc" and (not colon or not host or not port.isdigit())):
        raise ConfigError(f"--scheduler {address!r}: expected tcp://HOST:PORT, e.g. "
                          "tcp://10.0.0.5:8786")
    return address


def open_client(scheduler: str | None, workers: int | None, *, retries: int,
                dashboard: str | None, processes: bool = True):
    """(client, cluster or None).  The embedded cluster: ``workers`` processes (default: the
    machine's CPUs), one thread each, listening on 127.0.0.1 only."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(check_scheduler(scheduler), timeout="30s"), None
    n = workers or os.cpu_count() or 1
    extra: dict[str, Any] = {}
    if processes:  # threads (processes=False) talk in-process, no address at all
        extra.update(host="127.0.0.1", scheduler_port=0)
        # workers import archytas from this checkout (the nodes they start do too)
        pp = os.environ.get("PYTHONPATH")
        extra["env"] = {"PYTHONPATH": os.pathsep.join([str(REPO_ROOT)] + ([pp] if pp else []))}
    with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                               dashboard_address=dashboard if dashboard else None,
                               silence_logs=40, **extra)
    return Client(cluster), cluster


def dashboard_text(client) -> str:
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return "Dask dashboard: not available (needs bokeh: pip install 'bokeh>=3.1')"
    link = getattr(client, "dashboard_link", None)
    return f"Dask dashboard: {link}" if link else "Dask dashboard: off"


def _refuse_foreign_runs(plan: Plan, store: Store) -> tuple[list[Task], dict[str, dict]]:
    """(tasks still to run, results of those done); refuses a run folder that holds another
    scenario's finished run."""
    todo, done = [], {}
    for t in plan.tasks:
        res = is_complete(store, t)
        if res is not None:
            done[t.run_name] = res
            continue
        if store.read_text(f"{t.run_name}/{RESULT_FILE}") is not None:
            raise ConfigError(f"{store.where(t.run_name)} holds a finished run of another "
                              "scenario or seed; use another --out (a campaign folder resumes "
                              "the same campaign)")
        todo.append(t)
    return todo, done


def run_campaign(scenario: str, runs: int | None, out_dir: Path | str, jobs: int | None = None,
                 overrides: dict | None = None, progress: bool = True, *,
                 sweep: dict | None = None, scheduler: str | None = None, client=None,
                 retries: int = 2, dashboard: str | None = None,
                 processes: bool = True) -> dict:
    """Run the campaign and write its table and report; returns the campaign dict.

    ``jobs`` = embedded workers (default: CPUs); ``overrides`` = the launcher's (``seed`` is the
    base seed); ``sweep`` = ``campaign_plan`` sweep table; ``client`` = a Dask client to use
    (the caller's cluster; nothing started or closed here)."""
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"retries = {retries!r} must be an integer >= 0")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"workers = {jobs!r} must be an integer >= 1")
    if scheduler:
        check_scheduler(scheduler)
    plan = build_plan(scenario, runs, overrides, sweep)  # refused here, before any submission
    try:
        store = Store(out_dir)
        store.mkdir()
    except (ValueError, OSError) as exc:
        raise ConfigError(f"--out {out_dir}: {exc}") from None
    out = store.local
    todo, results = _refuse_foreign_runs(plan, store)
    (out / "campaign_plan.json").write_text(json.dumps(plan.to_json(), indent=2, default=str))
    store.upload_files(["campaign_plan.json"])
    t0 = time.monotonic()
    failures: list[dict] = []
    skipped = sorted(results)
    own = None
    n_workers = 0
    sched_text = "nothing to run"
    if todo:
        if client is None:
            client, own = open_client(scheduler, jobs, retries=retries, dashboard=dashboard,
                                      processes=processes)
        try:
            from distributed import as_completed

            n_workers = len(client.scheduler_info().get("workers", {}))
            sched_text = client.scheduler.address if scheduler or own is None else \
                f"embedded LocalCluster {client.scheduler.address}"
            if progress:
                print(f"campaign: {len(todo)} run(s) to do, {len(skipped)} already done; "
                      f"{n_workers} worker(s) at {client.scheduler.address}", file=sys.stderr)
                print(dashboard_text(client), file=sys.stderr)
            nonce = uuid.uuid4().hex[:8]
            where = store.url if store.remote else str(out)
            futs = {client.submit(run_task, t, where, key=f"{t.key}-{nonce}", retries=retries,
                                  pure=False): t for t in todo}
            bar = _Bar(len(futs), progress)
            for fut in as_completed(list(futs)):
                t = futs[fut]
                try:
                    results[t.run_name] = fut.result()
                    bar.update(True)
                except Exception as exc:  # noqa: BLE001 -- a failed run is reported, others go on
                    failures.append({"seed": t.seed, "cell": t.cell.index,
                                     "run_name": t.run_name,
                                     "run_dir": store.where(t.run_name),
                                     "error": f"{type(exc).__name__}: {exc}"})
                    bar.update(False)
        finally:
            if own is not None:
                client.close()
                own.close()
                if sys.platform.startswith("linux"):
                    reap_orphans(out)  # no worker is left: any bench process here is orphaned
    wall = time.monotonic() - t0
    return _finish(plan, store, results, failures, skipped, wall, n_workers, sched_text)


def _finish(plan: Plan, store: Store, results: dict[str, dict], failures: list[dict],
            skipped: list[str], wall: float, n_workers: int, sched_text: str) -> dict:
    out = store.local  # the report is written here (and uploaded when the store is a URL)
    ok = [results[t.run_name] for t in plan.tasks if t.run_name in results]
    rows = [r["row"] for r in ok]
    table = campaign_table.write_table(rows, out) if rows else {}
    cells_json = plan.to_json()["cells"]
    cells = []
    for c in cells_json:
        rs = [r for r in ok if r["cell"] == c["index"]]
        cells.append({**c, "runs": len(rs), "estimators": campaign_report.aggregate(
            rs, out, "" if len(plan.cells) == 1 else f"_{c['name']}")})
    summary = campaign_table.cell_summary(rows, cells_json)
    camp: dict[str, Any] = {
        "scenario": plan.scenario, "runs": len(plan.seeds), "seeds": list(plan.seeds),
        "jobs": n_workers, "workers": n_workers, "scheduler": sched_text,
        "overrides": plan.overrides, "sweep": plan.sweep, "swept": list(plan.swept),
        "fingerprint": plan.fingerprint, "wall_s": wall, "rows": len(rows), "table": table,
        "succeeded": len(ok), "failed": len(failures), "failures": failures,
        "skipped": skipped, "ran": sorted(set(results) - set(skipped)),
        "results": [{"seed": t.seed, "cell": t.cell.index, "run_dir": store.where(t.run_name),
                     "ok": t.run_name in results,
                     **({"estimators": {n: {k: e.get(k) for k in
                                            ("horizontal_95_m", "vertical_95_m", "samples")}
                                        for n, e in results[t.run_name]["navigation"].items()}}
                        if t.run_name in results else
                        {"error": next(f["error"] for f in failures
                                       if f["run_name"] == t.run_name)})}
                    for t in plan.tasks if t.run_name in results
                    or any(f["run_name"] == t.run_name for f in failures)],
        "cells": cells, "summary": summary,
        # one cell: its aggregates at the top level too (bench/bench_accuracy.py reads these)
        "estimators": cells[0]["estimators"] if len(cells) == 1 else {},
    }
    camp["h95_v95_plot"] = campaign_report.h95_v95_plot(cells, out / "campaign_h95_v95.png")
    camp["heat_maps"] = campaign_report.heat_maps(summary, dict(plan.sweep.get("grid") or {}),
                                                  out)
    write_atomic(out / "campaign.json", json.dumps(camp, indent=2, sort_keys=True, default=float))
    write_atomic(out / "campaign.md", campaign_report.markdown(camp))
    store.upload_files(sorted(p.name for p in out.glob("campaign*") if p.is_file()))
    camp["report_md"] = store.where("campaign.md")
    camp["table"] = {k: store.where(Path(v).name) for k, v in table.items()}
    camp["out"] = store.where("")
    return camp


def _parser() -> argparse.ArgumentParser:
    from archytas.app.cli import StrictParser

    p = StrictParser(
        prog="archytas campaign",
        description="Monte Carlo over seeds, and sweeps of scenario/fault parameters, on Dask "
                    "(docs/campaigns.md)",
        epilog="examples:\n"
               "  archytas campaign approach --runs 20\n"
               "  archytas campaign half-doublet --runs 3 --set duration_s=20 \\\n"
               "      --sweep gnss.correction_latency_s=0,1,2\n"
               "  archytas campaign approach --sweep-file sweeps/ramp.toml "
               "--scheduler tcp://10.0.0.5:8786 --out /shared/camp1")
    p.add_argument("scenario")
    p.add_argument("--runs", type=int, default=None,
                   help="seeds per cell (base, base+1, ...); or seeds = N in the sweep file")
    p.add_argument("--out", default=None,
                   help="campaign folder (default runs/campaign-<scenario>-<time>); an existing "
                        "one is resumed")
    p.add_argument("--workers", "--jobs", type=int, default=None, dest="workers",
                   help="embedded LocalCluster worker processes (default: the CPUs)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler instead of the embedded cluster")
    p.add_argument("--retries", type=int, default=2,
                   help="retries of a failed run or of a run whose worker died (default 2)")
    p.add_argument("--dashboard-address", default=DEFAULT_DASHBOARD,
                   help=f"embedded cluster's dashboard (default {DEFAULT_DASHBOARD})")
    p.add_argument("--no-dashboard", action="store_true")
    p.add_argument("--seed", type=int, default=None, help="base seed (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, dest="duration_s")
    p.add_argument("--profile", default=None)
    p.add_argument("--estimator", default=None)
    p.add_argument("--imu-grade", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario key for every run (TOML value), e.g. 'nav.replays=[]'")
    p.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2",
                   help="grid over a scenario key, e.g. faults.0.params.rate_mps=0.1,0.5")
    p.add_argument("--random", action="append", default=[], metavar="KEY=DIST:ARGS",
                   help="random sample, e.g. faults.0.start_s=uniform:10,30 "
                        "(uniform, loguniform, integers, choice)")
    p.add_argument("--samples", type=int, default=None, help="random draws per grid point")
    p.add_argument("--sample-seed", type=int, default=None)
    p.add_argument("--sweep-file", type=Path, default=None, help="TOML sweep (docs/campaigns.md)")
    p.add_argument("--quiet", action="store_true")
    return p


def cli(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    ov = {"seed": a.seed, "duration_s": a.duration_s, "gnss.profile": a.profile,
          "nav.estimator": a.estimator, "imu.grade": a.imu_grade}
    ov = {k: v for k, v in ov.items() if v is not None}
    sweep = load_sweep_file(a.sweep_file) if a.sweep_file else {}
    sweep = merge_sweeps(sweep, sweep_from_args(a.set, a.sweep, a.random, a.samples,
                                                a.sample_seed))
    sweep = {k: v for k, v in sweep.items() if v != {}}
    out = a.out or Path("runs") / f"campaign-{Path(a.scenario).stem}-" \
                                  f"{time.strftime('%Y%m%d-%H%M%S')}"
    c = run_campaign(a.scenario, a.runs, out, a.workers, ov, progress=not a.quiet, sweep=sweep,
                     scheduler=a.scheduler, retries=a.retries,
                     dashboard=None if a.no_dashboard else a.dashboard_address)
    print(campaign_report.markdown(c))
    print(f"campaign report: {c['report_md']}")
    print(f"campaign table: {c['table'].get('parquet', '(no run succeeded)')}")
    return 0 if c["succeeded"] else 1


if __name__ == "__main__":
    sys.exit(cli())
