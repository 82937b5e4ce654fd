"""The local launcher: every node of archytas/topology.py as its own process.

``run()`` is the main job (``archytas run``): fast mode by default, stops everything cleanly and
leaves a run folder.  ``up()`` (``archytas up``) brings the bench up in realtime mode for a ground
station until Ctrl-C.  A node that dies is reported by name with its last log lines; children get
``PR_SET_PDEATHSIG`` so even a SIGKILLed launcher leaves no orphan, and every exit path terminates
the process group of each child it started (by PID).
"""

from __future__ import annotations

import ctypes
import datetime as _dt
import importlib.util
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from archytas.app import runfolder
from archytas.scenario import (
    ENV_KEYS,
    ConfigError,
    Scenario,
    apply_overrides,
    dump_scenario_toml,
    load_scenario,
)
from archytas.topology import NODES, NodeSpec

REPO_ROOT = Path(__file__).resolve().parents[2]
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
PR_SET_PDEATHSIG = 1


# below this much free space in the run folder a node's failure is put down to a full disk
DISK_LOW_BYTES = 64 * 1024


class NodeFailed(RuntimeError):
    """A node exited with an error before the scenario was done."""


def _child_setup() -> None:  # runs in the child between fork and exec
    os.setsid()
    if _LIBC is not None:
        _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def module_available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


@dataclass
class Child:
    spec: NodeSpec
    proc: subprocess.Popen
    log_path: Path

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def default_run_dir(sc: Scenario) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return REPO_ROOT / "runs" / f"{sc.name}-{stamp}-s{sc.seed}"


class Bench:
    """One set of node processes for one scenario run."""

    def __init__(self, sc: Scenario, run_dir: Path, *, zenoh_port: int | None = None,
                 can_channel: str | None = None, mavlink_port: int | None = None,
                 dashboard_port: int | None = 0, nodes: list[str] | None = None,
                 extra_env: dict[str, str] | None = None, specs: list[NodeSpec] | None = None,
                 acl: bool | None = None, gcs: bool = False):
        """``gcs``: a bench for ground stations (``up``): the nav computer also serves the
        scenario's ``[nav] mavlink_out`` (QGroundControl's 14550 by default); otherwise only the
        bench's own monitor on ``mavlink_port`` (a run never sends to a user's ground station)."""
        self.sc = sc
        self.gcs = gcs
        self.run_dir = run_dir
        self.sim_t_s = 0.0  # the bench's sim time as the supervisor last read it (process faults)
        self.zenoh_port = zenoh_port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.zenoh_port}"
        self.can_channel = can_channel or f"239.74.67.1:{free_port(socket.SOCK_DGRAM)}"
        self.mavlink_port = mavlink_port or free_port(socket.SOCK_DGRAM)
        self.dashboard_port = dashboard_port
        self.children: list[Child] = []
        self.cpu_s: dict[str, float] = {}
        self.expected_dead: set[str] = set()  # killed on purpose (process faults)
        self.restarts: dict[str, int] = {}
        wanted = (
            specs
            if specs is not None
            else [
                n
                for n in NODES
                if nodes is None or n.name in nodes or n.name in ("router", "flight_dynamics")
            ]
        )
        self.specs = list(wanted)
        if specs is None and sc.gnss_bridge.enabled and (nodes is None or "gnss_bridge" in nodes):
            from archytas.topology import GNSS_BRIDGE

            at = next((i for i, n in enumerate(self.specs) if n.name == "flight_dynamics"),
                      len(self.specs))
            self.specs.insert(at, GNSS_BRIDGE)  # before the flight node starts the clock
        self.extra_env = extra_env or {}
        # Zenoh access control: on for the real topology unless ARCHYTAS_ZENOH_ACL=0
        if acl is None:
            acl = specs is None and os.environ.get("ARCHYTAS_ZENOH_ACL", "1") != "0"
        self.creds: dict[str, str] = {}
        self.acl_path: Path | None = None
        if acl:
            from archytas.bus.acl import make_credentials, write_router_acl

            self.creds = make_credentials()
            self.acl_path = write_router_acl(run_dir / "zenoh", self.creds)

    def login(self, node: str) -> tuple[str | None, str | None]:
        """(user, password) a process logs in to the router with (None when ACL is off); a
        wrong password while a ``bad_credentials`` fault on it is active at ``sim_t_s``."""
        if node in self.creds:
            if self._bad_login(node):
                import secrets

                return node, "wrong-" + secrets.token_hex(8)
            return node, self.creds[node]
        return None, None

    def _bad_login(self, node: str) -> bool:
        t = self.sim_t_s
        for f in self.sc.faults:
            if f.type == "bad_credentials" and f.target == node:
                start = f.start_s or 0.0
                if start <= t and (f.duration_s <= 0 or t < start + f.duration_s):
                    return True
        return False

    def env(self, node: str | None = None) -> dict[str, str]:
        env = dict(os.environ)
        env.pop("ARCHYTAS_ZENOH_USER", None)
        env.pop("ARCHYTAS_ZENOH_PASSWORD", None)
        user, password = self.login(node) if node else (None, None)
        if user:
            env["ARCHYTAS_ZENOH_USER"], env["ARCHYTAS_ZENOH_PASSWORD"] = user, password
        env.update(
            {
                "ARCHYTAS_SCENARIO": str(self.run_dir / "scenario.toml"),
                "ARCHYTAS_RUN_DIR": str(self.run_dir),
                "ARCHYTAS_ZENOH": self.endpoint,
                "ARCHYTAS_MAVLINK_PORT": str(self.mavlink_port),
                "ARCHYTAS_DASHBOARD_PORT": str(self.dashboard_port or 0),
                "PYTHONUNBUFFERED": "1",
                "PYTHONSAFEPATH": "1",
                "PYTHONPATH": os.pathsep.join(
                    [str(REPO_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
                ),
            }
        )
        # the resolved scenario file carries every override; do not let stale ones leak in
        for var in ENV_KEYS.values():
            env.pop(var, None)
        if env.get("CAN_INTERFACE", "archytas_loopback") == "archytas_loopback":
            env["CAN_INTERFACE"] = "archytas_loopback"
            env["CAN_CHANNEL"] = self.can_channel
        if not self.gcs:
            env.setdefault("ARCHYTAS_MAVLINK_OUT", "none")
        env.update(self.extra_env)
        return env

    def lockstep_names(self) -> list[str]:
        return [s.name for s in self.specs if s.lockstep]

    def _args(self, spec: NodeSpec) -> list[str]:
        # -P (and PYTHONSAFEPATH in env(), for the nodes' own children): the working directory,
        # the run folder, is not put first on sys.path, so nothing placed there can shadow a
        # module of the bench; modules come from PYTHONPATH (the repository) and the venv
        args = [sys.executable, "-P", "-m", spec.module]
        if spec.name == "router":
            args += ["--listen", self.endpoint]
            if self.acl_path is not None:
                args += ["--acl", str(self.acl_path)]
        if spec.name == "flight_dynamics":
            args += ["--lockstep-nodes", ",".join(self.lockstep_names())]
        return args

    def _spawn(self, spec: NodeSpec, restart: int = 0,
               env_extra: dict[str, str] | None = None) -> Child:
        log_path = self.run_dir / "logs" / f"{spec.name}.log"
        env = self.env(spec.name)
        if restart:
            env["ARCHYTAS_RESTART"] = str(restart)  # a restarted node appends, never truncates
        env.update(env_extra or {})
        with open(log_path, "ab" if restart else "wb") as fh:
            if restart:
                fh.write(f"\n==== restart {restart} by the launcher ====\n".encode())
                fh.flush()
            proc = subprocess.Popen(  # noqa: S603 -- our node modules, sys.executable -m
                self._args(spec), stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    cwd=str(self.run_dir), preexec_fn=_child_setup)
        return Child(spec, proc, log_path)

    def start(self) -> None:
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        for spec in self.specs:
            self.children.append(self._spawn(spec))
            if spec.name == "router":
                self._wait_router()
                if self.acl_path is not None:  # tools find this run's logins by the port
                    from archytas.bus.acl import register_bench

                    register_bench(self.endpoint, self.run_dir)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> Child:
        """Fault injection: kill one node by its PID (its own process group)."""
        c = self.child(name)
        if c is None:
            raise KeyError(f"no running node {name!r}")
        self.expected_dead.add(name)
        try:
            os.killpg(c.proc.pid, sig)
        except ProcessLookupError:
            pass
        c.proc.wait(10)
        return c

    def restart(self, name: str, env_extra: dict[str, str] | None = None) -> Child:
        old = self.child(name)
        n = self.restarts.get(name, 0) + 1
        self.restarts[name] = n
        new = self._spawn(old.spec, restart=n, env_extra=env_extra)
        self.children[self.children.index(old)] = new
        self.expected_dead.discard(name)
        return new

    def _wait_router(self, timeout_s: float = 15.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.check_alive(allow_exit=False)
            try:
                with socket.create_connection(("127.0.0.1", self.zenoh_port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.05)
        raise NodeFailed(f"router did not listen on {self.endpoint} within {timeout_s} s")

    def child(self, name: str) -> Child | None:
        return next((c for c in self.children if c.spec.name == name), None)

    def check_alive(self, allow_exit: bool = True) -> None:
        for c in self.children:
            rc = c.proc.poll()
            if c.spec.name in self.expected_dead:
                continue
            if rc is not None and (rc != 0 or not allow_exit):
                raise NodeFailed(
                    f"node '{c.spec.name}' exited with code {rc}{self._disk_note()}; last lines "
                    f"of {c.log_path}:\n{c.tail()}"
                )

    def _disk_note(self) -> str:
        """A full run folder says so: the node's own log and report are on it, so its reason
        (a write refused with ENOSPC) may be nowhere else."""
        try:
            free = shutil.disk_usage(self.run_dir).free
        except OSError:
            return ""
        if free >= DISK_LOW_BYTES:
            return ""
        return (f" (the run folder's file system is full: {free} bytes free on {self.run_dir};"
                " its writes fail with ENOSPC)")

    def stop(self, grace_s: float = 3.0) -> None:
        """Terminate every child we started (by PID / its own process group)."""
        if self.acl_path is not None:
            from archytas.bus.acl import unregister_bench

            unregister_bench(self.endpoint)
        for c in reversed(self.children):
            if c.proc.poll() is None:
                try:
                    os.killpg(c.proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for c in self.children:
            left = max(0.0, deadline - time.monotonic())
            try:
                c.proc.wait(left)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(c.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                c.proc.wait()

    def pids(self) -> list[int]:
        return [c.proc.pid for c in self.children]

    def sample_cpu(self) -> None:
        """Last seen user+system CPU seconds per node (from /proc; for the benchmark figures)."""
        tick = os.sysconf("SC_CLK_TCK")
        for c in self.children:
            try:
                f = Path(f"/proc/{c.proc.pid}/stat").read_text().split(")")[1].split()
                self.cpu_s[c.spec.name] = (int(f[11]) + int(f[12])) / tick
            except (OSError, IndexError, ValueError):
                pass


class _Progress:
    """Progress from the flight node's truth.csv would race; watch the lockstep acks instead."""

    def __init__(self, bench: Bench, duration_s: float, enabled: bool):
        # always watch the acks (process faults are scheduled on them); print only if enabled
        self.display = enabled
        self.enabled = True
        self.duration_s = duration_s
        self.t = 0.0
        self.acks: dict[str, float] = {}  # newest ack of each node (process faults resume from it)
        self._session = None
        if True:
            try:
                from archytas.bus.zenoh_bus import open_client
                from archytas.contracts import keys
                from archytas.contracts.clock import Ack

                user, password = bench.login("launcher")
                self._session = open_client(bench.endpoint, user=user,
                                            password=password, retries=50)

                def on_ack(sample):
                    node = keys.ack_node(str(sample.key_expr))  # identity from the key only
                    try:
                        a = Ack.decode(sample.payload.to_bytes())
                    except (ValueError, KeyError, TypeError):
                        return
                    if node is None or a.node != node or not math.isfinite(a.sim_time_s):
                        return
                    self.t = max(self.t, a.sim_time_s)
                    self.acks[node] = max(self.acks.get(node, a.sim_time_s), a.sim_time_s)

                self._sub = self._session.declare_subscriber(keys.CLOCK_ACK_ALL, on_ack)
            except Exception as exc:  # noqa: BLE001 -- progress is cosmetic; never fail a run
                print(f"(no progress display: {exc})", file=sys.stderr)
                self.enabled = False

    def show(self, wall_s: float) -> None:
        if not (self.enabled and self.display):
            return
        frac = min(1.0, max(0.0, self.t / self.duration_s))
        if not sys.stderr.isatty():  # a log file gets a line per 10 %, not a carriage-return bar
            decile = int(10 * frac)
            if decile > getattr(self, "_decile", -1):
                self._decile = decile
                sys.stderr.write(f"sim {self.t:6.1f}/{self.duration_s:.0f} s  wall "
                                 f"{wall_s:5.1f} s\n")
            return
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] sim {self.t:6.1f}/{self.duration_s:.0f} s  wall "
                         f"{wall_s:5.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.display and sys.stderr.isatty():
            sys.stderr.write("\n")
        if self._session is not None:
            self._session.close()


class ProcessFaults:
    """The launcher's part of fault injection: ``process_kill`` (a node killed by PID and
    restarted after ``restart_after_s`` wall seconds, warm-starting from the wires alone) and
    ``router_restart`` (the Zenoh router down for ``down_s``), from the scenario's timeline at
    sim times read from the lockstep acks.

    Lockstep resume (fast mode): the flight node stalls on a dead lockstep node (it waits for its
    ack), so the restarted process is told, in its environment, the ack to announce instead of
    READY -- the dead process's last ack seen on the bus + the lockstep window, which releases
    the next window of truth -- and, for an emulator, the sim time it stays silent until: its
    last ack + ``restart_after_s`` (the outage in sim seconds, as in realtime, so the nav
    computer sees the wire lost).  The resume point comes from the bus (the launcher reads every
    ack), never from a file the killed process was writing (a SIGKILL between the truncation and
    the write of that file left it empty: the restarted process then said READY and the bench
    stalled for good -- the intermittent restart of phase 2)."""

    KINDS = ("process_kill", "router_restart")

    def __init__(self, bench: Bench, timeline, acks: dict[str, float] | None = None) -> None:
        self.bench = bench
        self.pending = sorted((f for f in timeline if f.kind in self.KINDS),
                              key=lambda f: f.start_s or 0.0)
        self.acks = acks if acks is not None else {}
        self.restart_at: dict[str, tuple[float, dict[str, str]]] = {}
        self._resuming: dict[str, tuple[float, dict]] = {}  # restarted: sim time then, kill entry
        self.log: list[dict] = []

    def _resume_env(self, name: str, sim_t_s: float, delay_s: float) -> tuple[dict[str, str], dict]:
        from archytas.contracts.clock import (
            ENV_DOWN_UNTIL_SIM_S,
            ENV_RESUME_SIM_S,
            LOCKSTEP_WINDOW_S,
        )

        spec = next((s for s in self.bench.specs if s.name == name), None)
        if spec is None or not spec.lockstep or self.bench.sc.mode != "fast":
            return {}, {}
        last = self.acks.get(name)
        base = max(last if last is not None and last >= 0 else sim_t_s, 0.0)
        resume = base + LOCKSTEP_WINDOW_S
        down_until = base + max(delay_s, 0.0)
        env = {ENV_RESUME_SIM_S: f"{resume:.6f}", ENV_DOWN_UNTIL_SIM_S: f"{down_until:.6f}"}
        return env, {"last_ack_sim_s": None if last is None else round(last, 3),
                     "resume_ack_sim_s": round(resume, 3), "down_until_sim_s": round(down_until, 3)}

    def poll(self, sim_t_s: float) -> None:
        now = time.monotonic()
        self.bench.sim_t_s = sim_t_s  # a restart inside a bad_credentials window logs in wrong
        while self.pending and (self.pending[0].start_s or 0.0) <= sim_t_s:
            f = self.pending.pop(0)
            name = "router" if f.kind == "router_restart" else f.target
            if self.bench.child(name) is None:
                self.log.append({"fault": f.fault_id, "target": name, "error": "node not running"})
                continue
            sig = signal.SIGTERM if f.params.get("signal") == "SIGTERM" else signal.SIGKILL
            self.bench.kill(name, sig)
            delay = float(f.params.get("down_s", f.params.get("restart_after_s", 1.0)))
            entry = {"fault": f.fault_id, "kind": f.kind, "target": name,
                     "killed_at_sim_s": round(sim_t_s, 3), "restart_after_wall_s": delay,
                     "killed_wall_s": round(now, 3)}
            env, info = self._resume_env(name, sim_t_s, delay)
            entry.update(info)
            self.log.append(entry)
            print(f"fault {f.fault_id}: killed {name} at sim {sim_t_s:.2f} s", file=sys.stderr)
            if delay >= 0:
                self.restart_at[name] = (now + delay, env)
                self._resuming.pop(name, None)
                self._resuming[name] = (math.inf, entry)
        for name, (at, env) in list(self.restart_at.items()):
            if now >= at:
                del self.restart_at[name]
                self.bench.restart(name, env)
                self.log.append({"target": name, "restarted_at_sim_s": round(sim_t_s, 3),
                                 "restarted_wall_s": round(now, 3)})
                print(f"restarted {name} at sim {sim_t_s:.2f} s", file=sys.stderr)
                if name in self._resuming:
                    self._resuming[name] = (sim_t_s, self._resuming[name][1])
        # the bench clock moving again after a restart (figures: wall time from kill to resume)
        for name, (t_then, entry) in list(self._resuming.items()):
            if sim_t_s > t_then + 0.1:
                del self._resuming[name]
                entry["resumed_at_sim_s"] = round(sim_t_s, 3)
                entry["resumed_after_kill_wall_s"] = round(now - entry["killed_wall_s"], 2)


def _set_aside(run_dir: Path) -> Path:
    """``--force`` on a folder that holds an earlier run: its contents move, unchanged, into
    ``RUN/previous-<time>/`` (nothing is deleted, and nothing of it is merged into the new
    report)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    dest = run_dir / f"previous-{stamp}"
    k = 1
    while dest.exists():
        k += 1
        dest = run_dir / f"previous-{stamp}-{k}"
    entries = list(run_dir.iterdir())
    dest.mkdir()
    for p in entries:
        p.rename(dest / p.name)
    return dest


def prepare(scenario: str, out_dir: Path | None, overrides: dict[str, Any] | None,
            default_mode: str | None = None, force: bool = False) -> tuple[Scenario, Path]:
    """Resolve and validate everything before any process starts.  A non-empty ``out_dir`` is
    refused (its nav CSVs and reports would be merged into the new report) unless ``force``,
    which sets its contents aside (``_set_aside``)."""
    ov = dict(overrides or {})
    if default_mode and ov.get("mode") is None and not os.environ.get("ARCHYTAS_MODE"):
        ov["mode"] = default_mode
    sc = apply_overrides(load_scenario(scenario), ov)
    from archytas.contracts.faults import timeline_from_scenario

    timeline_from_scenario(sc.faults)  # a bad fault timeline is refused before anything starts
    run_dir = Path(out_dir) if out_dir else default_run_dir(sc)
    run_dir = run_dir.resolve()
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--out {run_dir}: exists and is not a folder")
    if run_dir.is_dir() and any(run_dir.iterdir()):
        if not force:
            names = sorted(p.name for p in run_dir.iterdir())
            shown = ", ".join(names[:5]) + (", ..." if len(names) > 5 else "")
            raise ConfigError(f"--out {run_dir} is not empty ({shown}): its files would be "
                              "merged into this run's report; choose a new folder, or pass "
                              "--force to move its contents into a previous-<time>/ subfolder")
        moved = _set_aside(run_dir)
        print(f"--force: the earlier contents of {run_dir} are now in {moved.name}/",
              file=sys.stderr)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {run_dir}: cannot create the run folder: {exc}") from None
    header = f"scenario as run ({sc.name}), resolved from {sc.source_path} with overrides {ov}"
    (run_dir / "scenario.toml").write_text(dump_scenario_toml(sc, header))
    return sc, run_dir


def run(scenario: str, out_dir: Path | None = None, overrides: dict[str, Any] | None = None, *,
        progress: bool = True, zenoh_port: int | None = None, can_channel: str | None = None,
        mavlink_port: int | None = None, dashboard_port: int | None = 0,
        nodes: list[str] | None = None, stall_timeout_s: float = 120.0,
        evaluate: bool = True, force: bool = False) -> dict:
    """Run one scenario end to end; returns the report dict (also written to RUN/report.json).
    A run that fails (a node died, a stall, Ctrl-C) still leaves report.json, with ``failed``
    saying why, and a ``FAILED`` marker file (``record_failure``)."""
    sc, run_dir = prepare(scenario, out_dir, overrides, default_mode="fast", force=force)
    bench = Bench(sc, run_dir, zenoh_port=zenoh_port, can_channel=can_channel,
                  mavlink_port=mavlink_port, dashboard_port=dashboard_port, nodes=nodes)
    t0 = time.monotonic()
    prog = None
    faults = None
    failure: BaseException | None = None
    try:
        bench.start()
        prog = _Progress(bench, sc.duration_s, progress)
        from archytas.contracts.faults import timeline_from_scenario

        faults = ProcessFaults(bench, timeline_from_scenario(sc.faults), prog.acks)
        flight = bench.child("flight_dynamics")
        last_t, last_change = -1.0, time.monotonic()
        while flight.proc.poll() is None:
            faults.poll(prog.t)
            bench.check_alive()
            now = time.monotonic()
            if prog.t != last_t:
                last_t, last_change = prog.t, now
            elif prog.enabled and now - last_change > stall_timeout_s:
                raise NodeFailed(f"no progress for {stall_timeout_s} s at sim t={prog.t:.2f}")
            prog.show(now - t0)
            bench.sample_cpu()
            time.sleep(0.1)
        bench.check_alive()
        # the others finish once they have processed up to the final time
        deadline = time.monotonic() + 60.0
        while any(c.proc.poll() is None for c in bench.children if c.spec.name != "router"):
            bench.check_alive()
            if time.monotonic() > deadline:
                late = [c.spec.name for c in bench.children
                        if c.spec.name != "router" and c.proc.poll() is None]
                raise NodeFailed("nodes did not finish after the scenario ended: "
                                 f"{', '.join(late)}")
            bench.sample_cpu()
            time.sleep(0.05)
    except BaseException as exc:
        failure = exc
        raise
    finally:
        if prog is not None:
            prog.close()
        bench.stop()
        if failure is not None:
            meta = runfolder.run_meta(sc, run_dir, time.monotonic() - t0)
            meta["cpu_s"] = {k: round(v, 2) for k, v in bench.cpu_s.items()}
            meta["process_faults"] = faults.log if faults is not None else []
            record_failure(run_dir, meta, failure)
    wall_s = time.monotonic() - t0
    meta = runfolder.run_meta(sc, run_dir, wall_s)
    meta["cpu_s"] = {k: round(v, 2) for k, v in bench.cpu_s.items()}
    meta["process_faults"] = faults.log if faults is not None else []
    meta["replays"] = run_replays(sc, run_dir, progress)
    try:
        return runfolder.finalize(run_dir, meta, evaluate=evaluate)
    except OSError as exc:  # a full disk: an error that says so, not a traceback
        record_failure(run_dir, meta, exc)
        raise NodeFailed(f"the run completed but its report could not be written: {exc}"
                         ) from exc


def record_failure(run_dir: Path, meta: dict, exc: BaseException) -> None:
    """A failed run's report.json (``failed``: what and why; the nodes' reports as far as they
    got, no evaluation) and its ``FAILED`` marker; a failure to write them is printed, never
    raised over the original error."""
    from archytas.runio import failure_marker

    what = "interrupted" if isinstance(exc, KeyboardInterrupt) else type(exc).__name__
    detail = str(exc) or what
    meta = {**meta, "failed": {"error": what, "message": detail}}
    for write in (lambda: failure_marker(run_dir, f"run failed: {what}", detail),
                  lambda: runfolder.finalize(run_dir, meta, evaluate=False)):
        try:
            write()
        except Exception as werr:  # noqa: BLE001 -- the run's own error is the one to raise
            print(f"could not record the failure in {run_dir}: {werr}", file=sys.stderr)


def run_replays(sc: Scenario, run_dir: Path, progress: bool = True) -> dict:
    """The scenario's ``nav.replays`` variants: the nav computer alone on this run's wires
    (so estimators are compared on identical data, seed Table 4.2)."""
    done: dict[str, Any] = {}
    variants = [v for v in sc.nav.replays if v != sc.nav.estimator]
    if not variants or not (run_dir / "can.log").exists():
        return done
    from nav_computer.replay import replay_run

    for variant in variants:
        est, _, suffix = variant.partition("-")
        overrides = {"use_accelerometers": False} if suffix == "noaccel" else None
        t0 = time.monotonic()
        if progress:
            print(f"replay {variant} on the recorded wires ...", file=sys.stderr)
        try:
            replay_run(run_dir, est, None, config_overrides=overrides, tag=variant)
            done[variant] = {"ok": True, "wall_s": round(time.monotonic() - t0, 2)}
        except Exception as exc:  # noqa: BLE001 -- a failed variant must not lose the report
            done[variant] = {"ok": False, "error": repr(exc)}
            print(f"replay {variant} failed: {exc!r}", file=sys.stderr)
    return done


def _bridge_addresses(bench: Bench, timeout_s: float = 10.0) -> str:
    """What the GNSS bridge bound (it writes RUN/gnss_bridge.json once its ports are open)."""
    import json

    path = bench.run_dir / "gnss_bridge.json"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        bench.check_alive()
        try:
            a = json.loads(path.read_text())
        except (OSError, ValueError):
            time.sleep(0.05)
            continue
        parts = [f"UBX tcp {a['ubx_tcp']}" if "ubx_tcp" in a else "",
                 f"UBX pty {a['ubx_pty']}" if "ubx_pty" in a else "",
                 f"RTCM 3 tcp {a['rtcm_tcp']}" if "rtcm_tcp" in a else "",
                 f"NTRIP http://{a['ntrip']}" if "ntrip" in a else ""]
        return "; ".join(p for p in parts if p)
    return f"(the bridge wrote no {path.name} within {timeout_s:g} s)"


def mavlink_key_for_run(run_dir: Path) -> tuple[dict[str, str], str | None]:
    """A MAVLink signing passphrase for this run (``RUN/mavlink.key``, 0600 from its creation),
    unless the user configured one or opted out of signing; (environment for the nodes, the
    passphrase to show or None)."""
    import secrets

    from archytas.mavlink_security import ENV_KEY, ENV_KEY_FILE, ENV_UNSIGNED

    if os.environ.get(ENV_KEY) or os.environ.get(ENV_KEY_FILE) or os.environ.get(ENV_UNSIGNED):
        return {}, None
    phrase = secrets.token_urlsafe(18)  # a passphrase (sha256 of it is the key), not raw hex
    path = run_dir / "mavlink.key"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(phrase + "\n")
    return {ENV_KEY_FILE: str(path)}, phrase


def up(scenario: str, out_dir: Path | None = None, overrides: dict[str, Any] | None = None, *,
       dashboard_port: int = 8765, mavlink_port: int | None = None, zenoh_port: int = 7447,
       force: bool = False) -> int:
    """Realtime bench for a ground station; Ctrl-C stops it and leaves no orphan.  The nav
    computer sends to the scenario's ``[nav] mavlink_out`` (QGroundControl's udp 14550 by
    default) and to the bench's own monitor on ``mavlink_port`` (a free port unless given)."""
    ov = dict(overrides or {})
    if ov.get("gnss_bridge.enabled") is None and not os.environ.get("ARCHYTAS_GNSS_BRIDGE"):
        ov["gnss_bridge.enabled"] = True  # a live bench serves the GNSS wires to standard tools
    sc, run_dir = prepare(scenario, out_dir, ov, default_mode="realtime", force=force)
    key_env, phrase = mavlink_key_for_run(run_dir)
    bench = Bench(sc, run_dir, zenoh_port=zenoh_port, mavlink_port=mavlink_port,
                  dashboard_port=dashboard_port, gcs=True, extra_env=key_env)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    t0 = time.monotonic()
    failure: BaseException | None = None
    try:
        bench.start()
        print(f"bench up: run folder {run_dir}", file=sys.stderr)
        print(f"  MAVLink: {', '.join(sc.nav.mavlink_out) or 'no ground-station endpoint'} "
              f"(the bench's monitor on udp 127.0.0.1:{bench.mavlink_port}); dashboard "
              f"http://127.0.0.1:{dashboard_port}/ ; zenoh {bench.endpoint}; Ctrl-C stops",
              file=sys.stderr)
        if phrase is not None:
            print(f"  MAVLink signing: reads need no key; to set parameters or inject faults sign "
                  f"with passphrase {phrase} (MAVProxy: signing key {phrase}; pymavlink: "
                  "setup_signing(hashlib.sha256(passphrase).digest())), key file "
                  f"{run_dir / 'mavlink.key'}; ARCHYTAS_MAVLINK_UNSIGNED=1 runs without it",
                  file=sys.stderr)
        if sc.gnss_bridge.enabled:
            print(f"  GNSS: {_bridge_addresses(bench)}", file=sys.stderr)
        announced = False
        while not stop.is_set():
            bench.check_alive()
            flight = bench.child("flight_dynamics")
            if flight and flight.proc.poll() == 0 and not announced:
                print("scenario finished; the bench stays up until Ctrl-C", file=sys.stderr)
                announced = True
            stop.wait(0.2)
    except NodeFailed as exc:
        failure = exc
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except BaseException as exc:
        failure = exc
        raise
    finally:
        bench.stop()
        meta = runfolder.run_meta(sc, run_dir, time.monotonic() - t0)
        if failure is not None:
            record_failure(run_dir, meta, failure)
        else:
            runfolder.finalize(run_dir, meta, evaluate=False)
    return 0
