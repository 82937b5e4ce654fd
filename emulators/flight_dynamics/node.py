"""The flight-dynamics node: owns the bench's simulation clock and publishes truth.

``main(ctx, args)`` runs ``sim.FlightSim`` for the scenario and, for every 200 Hz sample
(t = 0 .. duration inclusive), writes a row of ``RUN/truth.csv`` and puts the encoded
``TruthState`` on ``keys.TRUTH`` (reliable, blocking congestion control: nothing dropped).

- ``fast`` (lockstep, contracts.clock): waits until every lockstep node has said READY, then
  before publishing sample t waits until every node has acknowledged t - LOCKSTEP_WINDOW_S.
  The samples, and so every node's inputs, are fixed by the scenario and its seed.
- ``realtime``: sample t is published at wall instant start + t (paced against one start
  instant, so it does not drift); acks are ignored.

At the end it publishes ``Done(final_sim_time_s)`` on ``keys.CLOCK_DONE`` (repeated over about
0.5 s for late subscribers) and writes ``reports/flight_dynamics.json``.  SIGTERM/SIGINT stop it
cleanly (Done with reason "stopped", report written, exit 0).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from typing import Any

from archytas.clock import LockstepGate
from archytas.contracts import keys
from archytas.contracts import truth as truth_contract
from archytas.contracts.clock import Done
from archytas.node import NodeContext
from archytas.topology import lockstep_nodes

from .csv_writer import CsvWriterProcess
from .sim import DT_S, FlightSim

NODE = "flight_dynamics"
PROGRESS_EVERY_S = 10.0
DONE_REPEATS = 5
DONE_SPACING_S = 0.1
# how long the clock waits for a lagging node, and for every node's READY; a slow host (a
# User-Mode Linux guest with one CPU, a loaded CI machine) sets them longer in the environment
STALL_LIMIT_S = 30.0
READY_TIMEOUT_S = 60.0


def _env_seconds(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        v = float(raw)
    except ValueError:
        raise SystemExit(f"{NODE}: {name}={raw!r} is not a number of seconds") from None
    if not (math.isfinite(v) and v > 0.0):
        raise SystemExit(f"{NODE}: {name}={raw!r} must be a positive number of seconds")
    return v

def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--lockstep-nodes",
        default=None,
        help="comma list of the nodes the clock waits for in fast mode "
        "(default: archytas.topology.lockstep_nodes(); '' for none)",
    )
    p.add_argument(
        "--ready-timeout",
        type=float,
        default=None,
        help="seconds to wait for every lockstep node's READY (fast mode; default "
             f"$ARCHYTAS_READY_TIMEOUT_S or {READY_TIMEOUT_S:g})",
    )


def _log(msg: str) -> None:
    print(f"{NODE}: {msg}", flush=True)


class _Stop:
    def __init__(self) -> None:
        self.event = threading.Event()

    def install(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.event.set())


def _wait_ready(gate: LockstepGate, timeout_s: float, stop: threading.Event) -> list[str]:
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        missing = gate.wait_ready(min(0.5, max(0.0, deadline - time.monotonic())))
        if not missing or time.monotonic() >= deadline:
            return missing
    return gate.missing()


def _wait_acks(gate: LockstepGate, t_s: float, stop: threading.Event) -> None:
    """gate.wait_until in short slices, so that SIGTERM is honoured while a node lags."""
    waited = 0.0
    while not stop.is_set():
        try:
            gate.wait_until(t_s, stall_timeout_s=0.5)
            return
        except TimeoutError:
            waited += 0.5
            if waited >= _env_seconds("ARCHYTAS_STALL_LIMIT_S", STALL_LIMIT_S):
                raise


def run(
    ctx: NodeContext,
    nodes: list[str],
    ready_timeout_s: float,
    stop: threading.Event | None = None,
    session=None,
) -> int:
    """The node's body (``main`` wires flags and signals around it)."""
    from archytas.bus.zenoh_bus import open_client, reliable_publisher

    stop = stop or threading.Event()
    sc = ctx.scenario
    sim = FlightSim(sc)
    own_session = session is None
    session = session or open_client(ctx.zenoh_endpoint)
    pub = reliable_publisher(session, keys.TRUTH)
    done_pub = reliable_publisher(session, keys.CLOCK_DONE)
    gate = LockstepGate(session, nodes) if ctx.lockstep and nodes else None
    n_steps = round(sc.duration_s / DT_S)
    reason, rc = "end of scenario", 0
    _log(
        f"scenario {sc.name} seed {sc.seed} mode {sc.mode} duration {sc.duration_s:.1f} s, "
        f"{sc.aircraft.model} trimmed: elevator {sim.trim.elevator_deg:.2f} deg, "
        f"throttle {sim.trim.throttle_norm:.3f}, pitch {sim.trim.pitch_rad * 57.2958:.2f} deg; "
        f"lockstep nodes: {', '.join(nodes) if gate else 'none'}"
    )
    if gate is not None:
        missing = _wait_ready(gate, ready_timeout_s, stop)
        if missing and not stop.is_set():
            _log(
                f"ERROR: lockstep nodes not ready after {ready_timeout_s:.0f} s: "
                f"{', '.join(missing)}"
            )
            reason, rc = f"lockstep nodes not ready: {', '.join(missing)}", 1
    samples = 0
    t_s = 0.0
    writer = CsvWriterProcess(ctx.run_dir / "truth.csv")
    wall0 = time.monotonic()
    try:
        st = sim.state
        next_progress = 0.0
        window = gate.window_s if gate is not None else 0.0
        try:
            for k in range(n_steps + 1):
                if rc or stop.is_set():
                    break
                if k:
                    st = sim.step()
                t_s = st.t_s
                if gate is not None:
                    if t_s >= window - 1e-9:  # READY (-1) only clears samples before the window
                        _wait_acks(gate, t_s, stop)
                        if stop.is_set():
                            break
                elif not ctx.lockstep:
                    delay = wall0 + t_s - time.monotonic()
                    if delay > 0 and stop.wait(delay):
                        break
                payload = truth_contract.encode_truth_fast(st)
                writer.write(payload)
                pub.put(payload)
                samples += 1
                if t_s >= next_progress - 1e-9:
                    _log(
                        f"t = {t_s:7.1f} s  alt {st.alt_m:7.1f} m  airspeed "
                        f"{st.airspeed_mps:5.1f} m/s  "
                        f"phase {sim.phase.name}"
                    )
                    next_progress += PROGRESS_EVERY_S
        except TimeoutError as exc:
            _log(f"ERROR: {exc}")
            reason, rc = "lockstep stalled", 1
    finally:
        wall_s = time.monotonic() - wall0  # the clock's own run (realtime_factor)
        if writer.close() != 0:
            _log(f"ERROR: truth.csv writer failed ({writer.broken or 'its exit code'}): "
                 "truth.csv is incomplete")
            rc = rc or 1
        csv_flush_s = time.monotonic() - wall0 - wall_s
    if stop.is_set() and rc == 0:
        reason = "stopped"
    final_t = t_s if samples else 0.0
    for i in range(DONE_REPEATS):
        done_pub.put(Done(final_t, reason).encode())
        if i < DONE_REPEATS - 1:
            time.sleep(DONE_SPACING_S)
    report: dict[str, Any] = {
        "mode": sc.mode,
        "reason": reason,
        "sim_duration_s": final_t,
        "wall_s": wall_s,
        "realtime_factor": final_t / wall_s if wall_s > 0 else None,
        "samples": samples,
        "truth_csv_flush_s": csv_flush_s,  # after the last sample, until truth.csv was complete
        "rate_hz": 1.0 / DT_S,
        "aircraft": sc.aircraft.model,
        "trim": {
            "elevator_deg": sim.trim.elevator_deg,
            "throttle_norm": sim.trim.throttle_norm,
            "pitch_deg": sim.trim.pitch_rad * 57.29577951308232,
        },
        "lockstep_nodes": nodes if gate is not None else [],
    }
    if sim.metrics is not None:
        report["approach"] = sim.metrics.summary()
    ctx.write_report(report)
    _log(
        f"done: {reason}; {samples} samples, {final_t:.2f} s sim in {wall_s:.2f} s wall "
        f"({report['realtime_factor'] or 0:.1f}x)"
    )
    if gate is not None:
        gate.close()
    pub.undeclare()
    done_pub.undeclare()
    if own_session:
        session.close()
    sim.close()
    return rc


def main(ctx: NodeContext, args: argparse.Namespace) -> int:
    nodes = (
        lockstep_nodes()
        if args.lockstep_nodes is None
        else [n.strip() for n in args.lockstep_nodes.split(",") if n.strip()]
    )
    stop = _Stop()
    stop.install()
    ready_s = (args.ready_timeout if args.ready_timeout is not None
               else _env_seconds("ARCHYTAS_READY_TIMEOUT_S", READY_TIMEOUT_S))
    return run(ctx, nodes, ready_s, stop.event)


if __name__ == "__main__":  # pragma: no cover - see __main__.py
    sys.exit("run as: python -m emulators.flight_dynamics")
