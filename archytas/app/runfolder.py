"""The run folder and its report.json (the launcher's part; each node adds reports/<node>.json,
the ground station's evaluation adds reports/evaluation.json)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from archytas.runio import write_atomic
from archytas.scenario import Scenario


def run_meta(sc: Scenario, run_dir: Path, wall_s: float) -> dict:
    return {
        "scenario": sc.name,
        "seed": sc.seed,
        "profile": sc.gnss.profile,
        "imu_grade": sc.imu.grade,
        "estimator": sc.nav.estimator,
        "mode": sc.mode,
        "start_utc": sc.time.start_utc.isoformat(),
        "start_local": sc.time.start_local.strftime("%Y-%m-%d %H:%M:%S")
        + f" (UTC{sc.time.utc_offset_h:+g})",
        "start_gps_week": sc.time.start_gps.week,
        "start_gps_tow_s": sc.time.start_gps.tow_s,
        "run_dir": str(run_dir),
        "wall_s": round(wall_s, 3),
        "nodes_skipped": [],  # kept in the report schema; every node is always started
    }


def read_node_reports(run_dir: Path) -> dict[str, Any]:
    out = {}
    for p in sorted((run_dir / "reports").glob("*.json")):
        try:
            out[p.stem] = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            out[p.stem] = {"error": f"unreadable report: {exc}"}
    return out


def finalize(run_dir: Path, meta: dict, evaluate: bool = True) -> dict:
    """Evaluate (ground_station.evaluate, if present) and write report.json."""
    evaluation: dict = {}
    if evaluate:
        try:
            from ground_station.evaluate import evaluate_run
        except ImportError:
            evaluate_run = None
        if evaluate_run is not None:
            try:
                evaluation = evaluate_run(run_dir) or {}
            except Exception as exc:  # noqa: BLE001 -- the report is still written, saying why
                print(f"evaluation failed: {exc!r}", file=sys.stderr)
                evaluation = {"evaluation_error": repr(exc)}
    nodes = read_node_reports(run_dir)
    nodes.pop("evaluation", None)
    report = dict(meta)
    flight = nodes.get("flight_dynamics", {})
    sim = flight.get("sim_duration_s")
    report["sim_duration_s"] = sim
    report["realtime_factor"] = round(sim / meta["wall_s"],
                                      3) if sim and meta.get("wall_s") else None
    report["estimators"] = sorted(evaluation.get("estimators",
                                                 {}).keys()) or [meta.get("estimator")]
    report.update({k: v for k, v in evaluation.items() if k != "estimators"})
    report["navigation"] = evaluation.get("estimators", {})
    report["nodes"] = nodes
    write_atomic(run_dir / "report.json", json.dumps(report, indent=2, sort_keys=True,
                                                     default=float))
    return report
