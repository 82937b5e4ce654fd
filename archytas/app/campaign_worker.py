"""One campaign run on a Dask worker (``run_task``), and what it hands back: one flat row of
figures for the campaign table plus the series the campaign report aggregates.

The run goes through ``archytas.app.launcher.run`` on leased loopback ports
(``archytas.app.run_ports``), into ``<campaign>/<run name>/``.  When it is done the worker writes
``campaign_result.json`` into the run folder, last: a run folder is complete when that file is
there and names the same cell scenario and seed (a resumed campaign skips it).  A run folder left
by a dead attempt is removed before the next attempt, which counts itself in
``<campaign>/.attempts/<run name>/`` (a file per attempt).  The campaign folder may be an fsspec
URL (``campaign_store``): the run is then made in a local scratch folder and uploaded.

Row columns: ``cell``, ``seed``, ``p.<key>`` (the swept values), ``<estimator>.<figure path>``
(every number, flag and string of the evaluation of that estimator, e.g.
``ekf.horizontal_95_m``, ``ekf.integrity.vertical.hazardously_misleading``), ``gnss.<...>``, the
fault-run figures ``fault_onset_s`` / ``time_to_alert_s`` / ``first_alarm``, and ``meta.*``
(wall time, attempts, worker host, run folder: how the run went, not what it measured; left out
when runs are compared figure for figure).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from archytas.app.campaign_plan import Task
from archytas.app.campaign_store import Store

RESULT_FILE = "campaign_result.json"
RESULT_VERSION = 1
# nav computer events that are alarms (bench/bench_accuracy.py's definition): severity WARNING or
# worse, or these kinds; protection levels above the alert limit are availability, not alarms
ALARM_KINDS = ("sat_excluded", "integrity:", "wire:")
AVAILABILITY_KINDS = ("integrity:hpl_alarm", "integrity:vpl_alarm")
SEVERITY_WARNING = 4
# Stanford histogram: |error| and PL in bins of AL / STANFORD_BINS_PER_AL up to 2 AL (the last
# bin holds everything beyond, an unavailable PL included)
STANFORD_BINS_PER_AL = 40
STANFORD_SPAN_AL = 2.0
SKIP_FIGURES = ("plots", "_series", "requirements")


def flatten(d: Any, prefix: str) -> dict[str, Any]:
    """Nested dicts/lists -> ``{"a.b.0": value}``; numbers, bools and strings only."""
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            if k in SKIP_FIGURES:
                continue
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(d, (list, tuple)):
        if all(isinstance(x, str) for x in d):
            out[prefix] = "|".join(d)
        else:
            for i, v in enumerate(d):
                out.update(flatten(v, f"{prefix}.{i}"))
    elif isinstance(d, bool) or isinstance(d, str):
        out[prefix] = d
    elif isinstance(d, (int, float)):
        out[prefix] = d if not isinstance(d, float) else float(d)
    elif d is None:
        out[prefix] = None
    return out


def _alarm(e: dict) -> bool:
    kind = str(e.get("kind", ""))
    if kind.startswith("mode:init->") or kind.startswith(AVAILABILITY_KINDS):
        return False
    if kind.endswith(":off"):
        return False  # a condition ending (a wire back, an integrity flag cleared)
    return int(e.get("severity", 7)) <= SEVERITY_WARNING or kind.startswith(ALARM_KINDS)


def alert_figures(run_dir: Path, onset_s: float | None) -> dict[str, Any]:
    """Time from the first fault's onset to the nav computer's first alarm at or after it (its
    report's events, in sim time); None without a fault or without an alarm."""
    out: dict[str, Any] = {"fault_onset_s": onset_s, "time_to_alert_s": None,
                           "first_alarm": None, "alarms": None}
    try:
        rep = json.loads((run_dir / "reports" / "nav_computer.json").read_text())
    except (OSError, ValueError):
        return out
    events = [e for e in rep.get("events", []) if _alarm(e)]
    out["alarms"] = len(events)
    if onset_s is None:
        return out
    after = [e for e in events if float(e.get("sim_t_s", -math.inf)) >= onset_s]
    if after:
        first = min(after, key=lambda e: float(e["sim_t_s"]))
        out["time_to_alert_s"] = float(first["sim_t_s"]) - onset_s
        out["first_alarm"] = str(first.get("kind", ""))
    return out


def _series(run_dir: Path, name: str) -> dict[str, Any] | None:
    """Inside the evaluation window: time since start, position NEES (None without covariance),
    horizontal/vertical |error| and protection levels (None without them) of one estimator."""
    from archytas.contracts.integrity import alert_limits
    from ground_station import metrics, runio
    from ground_station.evaluate import approach_window

    geo = runio.load_geometry(run_dir)
    truth = runio.load_truth(run_dir, geo)
    c = runio.read_csv_columns(run_dir / f"nav_{name}.csv")
    if not c or "gps_s" not in c:
        return None
    t = c["gps_s"]
    ref, inside = runio.interp_truth(truth, t)
    err = runio.nav_enu(c, geo) - ref
    ok = inside & np.isfinite(err).all(axis=1)
    w = approach_window(geo, truth)
    if w is not None:
        ok &= (t >= w[0]) & (t <= w[1])
    if not ok.any():
        return None
    out: dict[str, Any] = {"t": t[ok] - geo.start_gps_s, "nees": None, "pl": None}
    if all(k in c for k in ("sig_e_m", "sig_n_m", "sig_u_m")):
        z = np.zeros(len(t))
        cov = metrics.covariance_enu(c["sig_e_m"], c["sig_n_m"], c["sig_u_m"],
                                     c.get("cov_en_m2", z), c.get("cov_eu_m2", z),
                                     c.get("cov_nu_m2", z))
        good = ok & np.isfinite(cov).all(axis=(1, 2))
        good &= (c["sig_e_m"] > 0) & (c["sig_n_m"] > 0) & (c["sig_u_m"] > 0)
        if good.any():
            out["nees"] = (t[good] - geo.start_gps_s, metrics.nees(err[good], cov[good]))
    if "hpl_m" in c and "vpl_m" in c and not np.isnan(c["hpl_m"][ok]).all():
        al = alert_limits(geo.operation)
        e = err[ok]
        out["pl"] = {"h_err": np.hypot(e[:, 0], e[:, 1]), "v_err": np.abs(e[:, 2]),
                     "hpl": c["hpl_m"][ok], "vpl": c["vpl_m"][ok], "hal_m": al.hal_m,
                     "val_m": al.val_m, "operation": al.operation}
    return out


def stanford_histogram(err: np.ndarray, pl: np.ndarray, al_m: float) -> list[list[int]]:
    """Counts[pl bin][error bin], bins of al / STANFORD_BINS_PER_AL, the last one open-ended;
    samples whose PL was not computed (NaN) are left out (as ``metrics.stanford_counts``)."""
    n = int(STANFORD_BINS_PER_AL * STANFORD_SPAN_AL)
    width = al_m / STANFORD_BINS_PER_AL
    e, p = np.abs(np.asarray(err, float)), np.asarray(pl, float)
    keep = ~np.isnan(p) & np.isfinite(e)
    ie = np.minimum((e[keep] / width).astype(int), n - 1)
    pk = p[keep]
    ip = np.where(np.isfinite(pk), np.minimum(np.floor(np.abs(pk) / width), n - 1), n - 1)
    h = np.zeros((n, n), dtype=np.int64)
    np.add.at(h, (ip.astype(int), ie), 1)
    return h.tolist()


def run_extras(run_dir: Path, estimators: list[str]) -> dict[str, Any]:
    """Per estimator: the NEES series (campaign ANEES) and the Stanford histograms."""
    out: dict[str, Any] = {}
    for name in estimators:
        try:
            s = _series(run_dir, name)
        except (OSError, KeyError, ValueError):
            s = None
        if s is None:
            continue
        e: dict[str, Any] = {}
        if s["nees"] is not None:
            e["nees_t_s"] = [float(x) for x in s["nees"][0]]
            e["nees"] = [float(x) for x in s["nees"][1]]
        if s["pl"] is not None:
            p = s["pl"]
            e["stanford"] = {
                "operation": p["operation"], "hal_m": p["hal_m"], "val_m": p["val_m"],
                "bins_per_al": STANFORD_BINS_PER_AL, "span_al": STANFORD_SPAN_AL,
                "horizontal": stanford_histogram(p["h_err"], p["hpl"], p["hal_m"]),
                "vertical": stanford_histogram(p["v_err"], p["vpl"], p["val_m"])}
        out[name] = e
    return out


def figures_row(task: Task, report: dict, run_dir: Path) -> dict[str, Any]:
    import tomllib

    from archytas.scenario import parse_scenario

    row: dict[str, Any] = {"cell": task.cell.index, "seed": task.seed}
    for k, v in task.cell.params.items():
        row[f"p.{k}"] = v if isinstance(v, (int, float, str, bool)) else json.dumps(v)
    for name, e in sorted((report.get("navigation") or {}).items()):
        row.update(flatten(e, name))
    gnss = report.get("gnss")
    if isinstance(gnss, dict):
        row.update(flatten(gnss, "gnss"))
    row["sim_duration_s"] = report.get("sim_duration_s")
    sc = parse_scenario(tomllib.loads(task.cell.scenario_toml))
    onset = min((f.start_s for f in sc.faults), default=None)
    row.update(alert_figures(run_dir, onset))
    return row


def is_complete(store: Store, task: Task) -> dict | None:
    """The stored result when the store holds a finished run of exactly this task."""
    text = store.read_text(f"{task.run_name}/{RESULT_FILE}")
    if text is None:
        return None
    try:
        res = json.loads(text)
    except ValueError:
        return None
    if (res.get("version") == RESULT_VERSION and res.get("seed") == task.seed
            and res.get("scenario_toml") == task.cell.scenario_toml
            and store.exists(f"{task.run_name}/report.json")):
        return res
    return None


def _parent_alive_launcher(ppid: int) -> bool:
    if ppid <= 1:
        return False
    try:
        return Path(f"/proc/{ppid}/comm").read_text().strip().startswith("python")
    except OSError:
        return False


def reap_orphans(out_dir: Path) -> list[int]:
    """SIGKILL bench processes of this campaign whose launcher is gone: a process whose working
    directory is one of the campaign's run folders (the launcher starts every node there) and
    whose parent is init or a subreaper rather than a Python launcher.  A worker killed mid-run
    takes its launcher along; PR_SET_PDEATHSIG sends its nodes SIGTERM, and a node that does not
    finish on it would otherwise hold its ports and CPU for good.  Linux /proc only; returns the
    PIDs killed."""
    root = str(Path(out_dir).resolve())
    killed = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            cwd = os.readlink(proc / "cwd").removesuffix(" (deleted)")
            if not cwd.startswith(root + os.sep):
                continue
            status = (proc / "status").read_text()
            ppid = int(next(x for x in status.splitlines() if x.startswith("PPid:")).split()[1])
        except (OSError, ValueError, StopIteration):
            continue
        if _parent_alive_launcher(ppid):
            continue
        try:
            os.kill(int(proc.name), signal.SIGKILL)
            killed.append(int(proc.name))
        except OSError:
            pass
    return killed


def _write_cell(out: Path, task: Task) -> Path:
    """``<campaign>/.cells/<cell>.toml``: the file the launcher is given (written atomically:
    runs of one cell on several workers write the same text at once)."""
    d = out / ".cells"
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{task.cell.name}.toml"
    tmp = d / f".{task.cell.name}.{socket.gethostname()}.{os.getpid()}.{threading.get_ident()}.tmp"
    tmp.write_text(task.cell.scenario_toml)
    tmp.replace(path)
    return path


def _cell_mode(task: Task) -> str:
    """The cell's mode (fast unless the campaign set it: ``build_plan``), given to the launcher,
    which would otherwise run fast whatever the cell's file says."""
    import tomllib

    return str(tomllib.loads(task.cell.scenario_toml).get("mode", "fast"))


def run_task(task: Task, out_dir: str) -> dict:
    """Run one seed of one cell (the Dask task).  Raises when the run fails, so Dask retries
    it; returns ``{"row", "extras", ...}`` (also written to ``RUN/campaign_result.json``)."""
    from archytas.app import launcher
    from archytas.app.run_ports import PortLease

    store = Store(out_dir)
    done = is_complete(store, task)
    if done is not None:  # a retry after the worker died between finishing and reporting
        return done
    attempts = store.add_attempt(task.run_name)
    reaped = reap_orphans(store.local) if sys.platform.startswith("linux") else []
    store.remove(task.run_name)  # what a dead attempt left: never mixed into this one
    run_dir = store.local / task.run_name
    if run_dir.exists():
        shutil.rmtree(run_dir)
    cell_path = _write_cell(store.local, task)
    t0 = time.monotonic()
    with PortLease(task.index) as ports:
        report = launcher.run(str(cell_path), out_dir=run_dir,
                              overrides={"seed": task.seed, "mode": _cell_mode(task)},
                              progress=False,
                              zenoh_port=ports.zenoh_port, can_channel=ports.can_channel,
                              mavlink_port=ports.mavlink_port, dashboard_port=0)
    wall = time.monotonic() - t0
    row = figures_row(task, report, run_dir)
    estimators = sorted((report.get("navigation") or {}).keys())
    row.update({"meta.wall_s": round(wall, 3), "meta.attempts": attempts,
                "meta.worker": f"{socket.gethostname()}:{os.getpid()}",
                "meta.run_dir": store.where(task.run_name), "meta.orphans_reaped": len(reaped),
                "meta.realtime_factor": report.get("realtime_factor")})
    res = {"version": RESULT_VERSION, "seed": task.seed, "cell": task.cell.index,
           "run_name": task.run_name, "scenario_toml": task.cell.scenario_toml,
           "row": row, "extras": run_extras(run_dir, estimators),
           "navigation": {n: {k: e.get(k) for k in
                              ("samples", "horizontal_95_m", "vertical_95_m",
                               "position_error_enu_m")}
                          for n, e in (report.get("navigation") or {}).items()}}
    tmp = run_dir / (RESULT_FILE + ".tmp")
    tmp.write_text(json.dumps(res, default=_json_default))
    tmp.replace(run_dir / RESULT_FILE)  # atomic: the folder is complete or it is not
    if store.remote:
        store.upload(run_dir, task.run_name, last=RESULT_FILE)
        shutil.rmtree(run_dir)
    return res


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
