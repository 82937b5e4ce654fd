"""docker-compose.yml, generated from the bench's process table (archytas/topology.py).

One service per node (the router included), all from one project image built from the repo's
Dockerfile, host networking (every service binds its own loopback port, nothing leaves the host),
configured only by environment, ``python -m <module>`` as the command.  The compose file and the
local launcher therefore describe the same topology by construction, and a test fails when the
checked-in file drifts from what this module generates:

    python -m archytas.app.compose --check   # exit 1 and a diff when docker-compose.yml is stale
    python -m archytas.app.compose --write   # rewrite it

Every setting is a compose variable with a default (``${ARCHYTAS_MODE:-realtime}``), so
``ARCHYTAS_MODE=fast ARCHYTAS_DURATION_S=10 podman-compose up`` needs no edit of the file.  Empty
overrides mean "the scenario file decides" (archytas.scenario.apply_overrides ignores empty values).

Start order is not relied on: podman-compose ignores ``depends_on`` conditions and healthchecks do
not run on these machines, so every client retries its router (archytas.bus.zenoh_bus.open_client)
and the flight node waits for every lockstep node's READY before it starts the clock.

``python -m archytas.app.compose probe`` is the smoke test's witness that truth flowed over the bus:
a Zenoh client that counts truth samples until the flight node says Done and writes the count
as JSON (ci/compose-smoke.sh runs it beside the stack, outside the compose file).
``python -m archytas.app.compose finalize --run-dir DIR`` adds what the launcher would have added to
the
run folder: ``scenario.toml`` and ``report.json``.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from archytas.runio import write_atomic
from archytas.scenario import ENV_KEYS
from archytas.topology import FLIGHT, NODES, NodeSpec

REPO_ROOT = Path(__file__).resolve().parents[2]
COMPOSE_PATH = REPO_ROOT / "docker-compose.yml"
IMAGE = "localhost/archytas:latest"
BASE_IMAGE = "localhost/bookworm-py"  # what ci/compose-smoke.sh imports; a registry user passes
#                                       ARCHYTAS_BASE_IMAGE=python:3.11-slim-bookworm
RUNS_MOUNT = "/runs"  # inside the containers; the host side is ${ARCHYTAS_RUNS:-./runs}


@dataclass(frozen=True)
class EnvVar:
    name: str
    default: str  # "" = let the scenario file / the node's own default decide
    doc: str


def bench_environment() -> tuple[EnvVar, ...]:
    """The environment every service gets (the run-time conventions in helpers/common.md)."""
    fixed = (
        EnvVar("ARCHYTAS_SCENARIO", "approach", "scenario name or TOML path inside the image"),
        EnvVar("ARCHYTAS_RUN_NAME", "compose", "run folder name under the runs volume"),
        EnvVar("ARCHYTAS_ZENOH", "tcp/127.0.0.1:7447", "router endpoint (loopback only)"),
        EnvVar("ARCHYTAS_MAVLINK_PORT", "14550", "UDP port of the ground station on 127.0.0.1"),
        EnvVar("ARCHYTAS_DASHBOARD_PORT", "8765", "HTTP dashboard on 127.0.0.1 (0 = off)"),
        EnvVar("CAN_INTERFACE", "archytas_loopback", "python-can interface (socketcan: override)"),
        EnvVar("CAN_CHANNEL", "", "python-can channel (empty: the interface's default)"),
    )
    # realtime by default: `up`-style use keeps the bench paced for a ground station
    defaults = {"ARCHYTAS_MODE": "realtime"}
    overrides = tuple(
        EnvVar(var, defaults.get(var, ""), f"override of scenario key {key}")
        for key, var in ENV_KEYS.items()
    )
    return fixed + overrides


def command(spec: NodeSpec, nodes: tuple[NodeSpec, ...] = NODES) -> list[str]:
    """``python -m <module>``; the flight node is told whom to wait for, as the launcher does.

    ``${ARCHYTAS_LOCKSTEP_NODES-...}`` (no colon): unset gives every lockstep node of the
    topology, set (even empty) gives that list, so a partial stack (``up router flight_dynamics``)
    runs too.
    """
    cmd = ["python", "-m", spec.module]
    if spec.name == FLIGHT.name:
        every = ",".join(n.name for n in nodes if n.lockstep)
        cmd += ["--lockstep-nodes", f"${{ARCHYTAS_LOCKSTEP_NODES-{every}}}"]
    return cmd


def service(spec: NodeSpec, nodes: tuple[NodeSpec, ...] = NODES) -> dict:
    """One compose service for one node (plain data; ``render`` writes it as YAML)."""
    env = {}
    for v in bench_environment():
        if v.name == "ARCHYTAS_RUN_NAME":
            continue  # used only to build ARCHYTAS_RUN_DIR
        env[v.name] = f"${{{v.name}:-{v.default}}}"
    env["ARCHYTAS_RUN_DIR"] = f"{RUNS_MOUNT}/${{ARCHYTAS_RUN_NAME:-compose}}"
    svc: dict = {"image": IMAGE}
    if spec.name == nodes[0].name:
        # the one image is built once, by the first service; podman-compose would otherwise run
        # one (parallel, uncached) build per service.  The others never pull: build first.
        svc["build"] = {"context": ".", "dockerfile": "Dockerfile",
                        "args": {"BASE": f"${{ARCHYTAS_BASE_IMAGE:-{BASE_IMAGE}}}"}}
    else:
        svc["pull_policy"] = "never"
    return svc | {
        "command": command(spec, nodes),
        "network_mode": "host",
        # one-shot scenario runs: a node that exits is reported, never silently restarted
        "restart": "no",
        # Python turns SIGINT into KeyboardInterrupt even as PID 1; nodes clean up on it
        "stop_signal": "SIGINT",
        "environment": dict(sorted(env.items())),
        "volumes": [f"${{ARCHYTAS_RUNS:-./runs}}:{RUNS_MOUNT}"],
    }


def compose_services(nodes: tuple[NodeSpec, ...] = NODES) -> dict[str, dict]:
    return {n.name: service(n, nodes) for n in nodes}


# ------------------------------------------------------------------------------------ rendering


def _scalar(v: object) -> str:
    # JSON strings are valid YAML double-quoted scalars; quoting everything avoids YAML 1.1
    # surprises ("no" -> false, "14550" -> int) in every compose implementation
    return json.dumps(v)


def _render_value(key: str, value: object, indent: int, out: list[str]) -> None:
    pad = " " * indent
    if isinstance(value, dict):
        out.append(f"{pad}{key}:")
        for k, v in value.items():
            _render_value(k, v, indent + 2, out)
    elif isinstance(value, list):
        out.append(f"{pad}{key}: [{', '.join(_scalar(x) for x in value)}]")
    else:
        out.append(f"{pad}{key}: {_scalar(value)}")


HEADER = """\
# GENERATED from archytas/topology.py by `python -m archytas.app.compose --write`; do not edit.
# `python -m archytas.app.compose --check` (and tests/test_compose.py) fail when this file is stale.
#
# One service per bench node, one image, host networking, loopback only.  See docs/compose.md.
#   podman-compose -p archytas build
#   ARCHYTAS_SCENARIO=half-doublet ARCHYTAS_MODE=fast podman-compose -p archytas up -d
# SocketCAN (a host with vcan0): add -f docker-compose.socketcan.yml.
"""


def render(nodes: tuple[NodeSpec, ...] = NODES) -> str:
    """docker-compose.yml, byte for byte."""
    out = [HEADER.rstrip("\n"), "services:"]
    for name, svc in compose_services(nodes).items():
        spec = next(n for n in nodes if n.name == name)
        out.append(f"  # {spec.role}")
        _render_value(name, svc, 2, out)
    return "\n".join(out) + "\n"


SOCKETCAN_OVERRIDE_HEADER = """\
# GENERATED from archytas/topology.py by `python -m archytas.app.compose --write`; do not edit.
# SocketCAN override: the CAN nodes use the host's vcan0 instead of the loopback virtual CAN.
# Needs a Linux host with the vcan module (docs/compose.md has the setup):
#   podman-compose -p archytas -f docker-compose.yml -f docker-compose.socketcan.yml up -d
"""
SOCKETCAN_PATH = REPO_ROOT / "docker-compose.socketcan.yml"


def render_socketcan(nodes: tuple[NodeSpec, ...] = NODES) -> str:
    out = [SOCKETCAN_OVERRIDE_HEADER.rstrip("\n"), "services:"]
    for n in nodes:
        if n.uses_can:
            _render_value(n.name, {"environment": {
                "CAN_INTERFACE": "socketcan",
                "CAN_CHANNEL": "${CAN_CHANNEL:-vcan0}",
            }}, 2, out)
    return "\n".join(out) + "\n"


# (file, its generator): what --write writes and --check compares
GENERATED: tuple[tuple[Path, Callable[[], str]], ...] = (
    (COMPOSE_PATH, render), (SOCKETCAN_PATH, render_socketcan))


def stale() -> list[str]:
    """Unified diffs of every generated file that differs from what topology gives (empty: none)."""
    diffs = []
    for path, fn in GENERATED:
        want = fn()
        have = path.read_text() if path.exists() else ""
        if have != want:
            diffs.append("".join(difflib.unified_diff(
                have.splitlines(keepends=True), want.splitlines(keepends=True),
                fromfile=f"{path.name} (checked in)", tofile=f"{path.name} (from topology)")))
    return diffs


# ---------------------------------------------------------------------------------------- probe


PROBE_DRAIN_MAX_S = 10.0  # after Done: how long the truth up to its final time may take to arrive


def probe(endpoint: str | None, out: Path, timeout_s: float,
          drain_max_s: float = PROBE_DRAIN_MAX_S) -> int:
    """Count truth samples on the bus until Done and every sample up to Done's final time;
    write ``{"samples": N, ...}`` to ``out``.

    Truth and Done arrive on two subscribers, whose callbacks Zenoh runs on its own threads: Done
    can be handled while truth samples published before it are still being delivered.  So Done
    alone does not end the count: the probe keeps both subscriptions until it has seen a truth
    sample at Done's final time (``complete``), or ``drain_max_s`` has passed without one (then
    ``complete`` is false and the shortfall shows in ``samples``), as the nodes' truth loop does."""
    from archytas.bus.zenoh_bus import open_client
    from archytas.contracts import keys
    from archytas.contracts.clock import Done
    from archytas.contracts.truth import decode_truth

    cv = threading.Condition()
    stats = {"samples": 0, "decode_errors": 0, "first_t_s": None, "last_t_s": None,
             "non_increasing": 0, "final_sim_time_s": None}
    done_seen = [False]

    def on_truth(sample) -> None:
        try:
            st = decode_truth(sample.payload.to_bytes())
        except ValueError:
            with cv:
                stats["decode_errors"] += 1
            return
        t = float(st.t_s)
        with cv:
            if stats["last_t_s"] is not None and t <= stats["last_t_s"]:
                stats["non_increasing"] += 1
            stats["samples"] += 1
            stats["first_t_s"] = t if stats["first_t_s"] is None else stats["first_t_s"]
            stats["last_t_s"] = t if stats["last_t_s"] is None else max(stats["last_t_s"], t)
            cv.notify_all()

    def on_done(sample) -> None:
        try:
            final = Done.decode(sample.payload.to_bytes()).final_sim_time_s
        except (ValueError, KeyError, TypeError):
            return
        with cv:
            stats["final_sim_time_s"] = final
            done_seen[0] = True
            cv.notify_all()

    def complete() -> bool:  # under cv
        final, last = stats["final_sim_time_s"], stats["last_t_s"]
        return done_seen[0] and (final is None or (last is not None and last >= final - 1e-9)
                                 or (final <= 0 and stats["samples"] == 0))

    session = open_client(endpoint)
    subs = [session.declare_subscriber(keys.TRUTH, on_truth),
            session.declare_subscriber(keys.CLOCK_DONE, on_done)]
    print("probe subscribed", flush=True)  # ci/compose-smoke.sh starts the nodes after this line
    with cv:
        finished = cv.wait_for(lambda: done_seen[0], timeout_s)
        whole = finished and cv.wait_for(complete, drain_max_s)
    for s in subs:
        s.undeclare()
    session.close()
    with cv:
        stats["done_seen"] = finished
        stats["complete"] = bool(whole)
        write_atomic(out, json.dumps(stats, indent=2, sort_keys=True))
        print(f"probe: {json.dumps(stats, sort_keys=True)}", flush=True)
    return 0 if finished and whole else 1


def finalize(run_dir: Path, wall_s: float | None) -> int:
    """What the launcher adds to a run folder, for a compose run: ``scenario.toml`` (the scenario
    as the nodes resolved it from the same environment) and ``report.json`` (merged reports)."""
    import os

    from archytas.app import runfolder
    from archytas.scenario import ConfigError, apply_overrides, dump_scenario_toml, load_scenario

    name = os.environ.get("ARCHYTAS_SCENARIO")
    if not name:
        print("finalize: set ARCHYTAS_SCENARIO (as for the services)", file=sys.stderr)
        return 2
    try:
        sc = apply_overrides(load_scenario(name))
    except ConfigError as exc:
        print(f"finalize: configuration error: {exc}", file=sys.stderr)
        return 2
    run_dir.mkdir(parents=True, exist_ok=True)
    toml = run_dir / "scenario.toml"
    if not toml.exists():
        toml.write_text(dump_scenario_toml(sc, header="scenario as run (docker compose)"))
    report = runfolder.finalize(run_dir, runfolder.run_meta(sc, run_dir, wall_s or 0.0))
    nodes = ", ".join(sorted(report["nodes"]))
    print(f"finalize: wrote {run_dir / 'report.json'} (nodes: {nodes})")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m archytas.app.compose", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--check", action="store_true", help="exit 1 with a diff when stale")
    g.add_argument("--write", action="store_true", help="rewrite the generated compose files")
    sub = p.add_subparsers(dest="cmd")
    pr = sub.add_parser("probe", help="count truth samples until Done (smoke test witness)")
    pr.add_argument("--zenoh", default=None, help="router endpoint ($ARCHYTAS_ZENOH)")
    pr.add_argument("--out", type=Path, required=True, help="JSON file to write")
    pr.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for Done")
    fi = sub.add_parser("finalize", help="write scenario.toml and report.json into a run folder")
    fi.add_argument("--run-dir", type=Path, required=True)
    fi.add_argument("--wall-s", type=float, default=None, help="wall-clock seconds of the run")
    a = p.parse_args(argv)
    if a.cmd == "finalize":
        return finalize(a.run_dir, a.wall_s)
    if a.cmd == "probe":
        return probe(a.zenoh, a.out, a.timeout)
    if a.write:
        for path, fn in GENERATED:
            path.write_text(fn())
            print(f"wrote {path}")
        return 0
    if a.check:
        diffs = stale()
        for d in diffs:
            sys.stdout.write(d)
        if diffs:
            print("\ndocker compose files are stale: run `python -m archytas.app.compose --write`",
                  file=sys.stderr)
            return 1
        print("docker compose files match archytas/topology.py")
        return 0
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
