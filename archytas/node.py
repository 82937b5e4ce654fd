"""What every node process shares: one set of flags, the resolved scenario, the run folder.

Each node is ``main(ctx)`` over a library that is testable without a bus; argument parsing lives
only under ``__main__`` (zenoh-python examples' habit).  Flags: ``--scenario`` (name or path),
``--run-dir``, ``--zenoh`` (router endpoint), and the overrides of ``scenario.ENV_KEYS``
(``--seed --duration --mode --profile --imu-grade --estimator``); environment variables fill
what flags leave out (``ARCHYTAS_SCENARIO``, ``ARCHYTAS_RUN_DIR``, ``ARCHYTAS_ZENOH``, ...).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from archytas.bus.zenoh_bus import endpoint_from_env
from archytas.runio import write_json_atomic
from archytas.scenario import ConfigError, Scenario, apply_overrides, load_scenario


@dataclass(frozen=True)
class NodeContext:
    node: str
    scenario: Scenario
    run_dir: Path
    zenoh_endpoint: str
    lockstep: bool  # True in fast mode

    def report_path(self) -> Path:
        return self.run_dir / "reports" / f"{self.node}.json"

    def write_report(self, data: dict[str, Any]) -> None:
        """A node's own figures; the launcher merges reports/*.json into report.json.  Atomic
        and durable (``archytas.runio.write_json_atomic``): a reader sees the old report or the
        new one, never half of one; a full disk raises ``RunFileError`` saying so."""
        write_json_atomic(self.report_path(), data)


def add_common_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--scenario", default=None,
                   help="scenario name or TOML path ($ARCHYTAS_SCENARIO)")
    p.add_argument("--run-dir", default=None, help="run folder ($ARCHYTAS_RUN_DIR)")
    p.add_argument("--zenoh", default=None,
                   help="router endpoint ($ARCHYTAS_ZENOH, tcp/127.0.0.1:7447)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--duration", type=float, default=None, dest="duration_s")
    p.add_argument("--mode", default=None, help="fast | realtime")
    p.add_argument("--profile", default=None, help="GNSS error profile: thesis-1994 | modern")
    p.add_argument("--imu-grade", default=None)
    p.add_argument("--estimator", default=None, help="complementary | ekf")
    return p


def overrides_from_args(a: argparse.Namespace) -> dict[str, Any]:
    return {
        "seed": a.seed,
        "duration_s": a.duration_s,
        "mode": a.mode,
        "gnss.profile": a.profile,
        "imu.grade": getattr(a, "imu_grade", None),
        "nav.estimator": a.estimator,
    }


def context_from_args(node: str, a: argparse.Namespace) -> NodeContext:
    name = a.scenario or os.environ.get("ARCHYTAS_SCENARIO")
    if not name:
        raise ConfigError("no scenario given: pass --scenario NAME or set ARCHYTAS_SCENARIO")
    sc = apply_overrides(load_scenario(name), overrides_from_args(a))
    run_dir = Path(a.run_dir or os.environ.get("ARCHYTAS_RUN_DIR") or f"runs/{sc.name}")
    run_dir.mkdir(parents=True, exist_ok=True)
    return NodeContext(node, sc, run_dir, endpoint_from_env(a.zenoh), sc.mode == "fast")


def run_node(node: str, main, description: str = "", extra_args=None) -> None:
    """Standard ``__main__`` for a node: parse, build context, call ``main(ctx[, args])``."""
    p = add_common_args(argparse.ArgumentParser(prog=f"archytas-{node}", description=description))
    if extra_args:
        extra_args(p)
    a = p.parse_args()
    try:
        ctx = context_from_args(node, a)
    except ConfigError as exc:
        print(f"{node}: configuration error: {exc}", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(ctx, a) if extra_args else main(ctx))
