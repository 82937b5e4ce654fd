"""Benchmark: the flight-dynamics truth at 200 Hz in fast mode (goal >= 100x real time,
<= 200 MB RSS).

1. the library alone (``FlightSim.run``), for each scenario;
2. the node process (``python -m emulators.flight_dynamics --mode fast --lockstep-nodes ''``)
   over a local router with one no-op truth subscriber, writing truth.csv as in a run.

    python -m bench.bench_flight [--scenario approach] [--no-node]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

GOAL_RT = 100.0
GOAL_RSS_MB = 200.0


def _rss_mb_self() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def bench_library(name: str) -> None:
    from archytas.scenario import load_scenario
    from emulators.flight_dynamics.sim import FlightSim

    sc = load_scenario(name)
    t0 = time.perf_counter()
    sim = FlightSim(sc)
    t1 = time.perf_counter()
    n = 0
    for _ in sim.run(sc.duration_s):
        n += 1
    t2 = time.perf_counter()
    rt = sc.duration_s / (t2 - t1)
    print(
        f"library {name:13s}: {sc.duration_s:6.1f} s sim, {n} samples at 200 Hz in "
        f"{t2 - t1:6.2f} s "
        f"(+{t1 - t0:.2f} s init/trim) -> {rt:6.1f}x real time (goal >= {GOAL_RT:.0f}x: "
        f"{'met' if rt >= GOAL_RT else 'NOT met'}); {1e6 * (t2 - t1) / n:5.1f} us/sample"
    )
    sim.close()


def _vm_hwm_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def bench_node(name: str) -> None:
    from archytas.app.launcher import free_port
    from archytas.bus.zenoh_bus import open_client
    from archytas.contracts import keys

    ep = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    router = subprocess.Popen(
        [sys.executable, "-m", "archytas.bus.router", "--listen", ep],
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env=env,
    )
    try:
        assert "router listening" in router.stdout.readline()
        session = open_client(ep)
        count = [0]
        sub = session.declare_subscriber(keys.TRUTH, lambda s: count.__setitem__(0, count[0] + 1))
        with tempfile.TemporaryDirectory() as run_dir:
            node = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "emulators.flight_dynamics",
                    "--scenario",
                    name,
                    "--run-dir",
                    run_dir,
                    "--zenoh",
                    ep,
                    "--mode",
                    "fast",
                    "--lockstep-nodes",
                    "",
                ],
                cwd=REPO,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.STDOUT,
            )
            peak = [0.0]

            def watch() -> None:
                while node.poll() is None:
                    peak[0] = max(peak[0], _vm_hwm_mb(node.pid))
                    time.sleep(0.2)

            th = threading.Thread(target=watch, daemon=True)
            th.start()
            node.wait(600)
            th.join()
            rep = json.loads((Path(run_dir) / "reports" / "flight_dynamics.json").read_text())
        time.sleep(0.5)  # let the last samples reach the subscriber before counting
        sub.undeclare()
        session.close()
        rt = rep["realtime_factor"]
        print(
            f"node    {name:13s}: {rep['sim_duration_s']:6.1f} s sim, {rep['samples']} "
            f"samples published "
            f"({count[0]} received by a no-op subscriber), truth.csv written, "
            f"{rep['wall_s']:.2f} s wall "
            f"-> {rt:6.1f}x real time (goal >= {GOAL_RT:.0f}x: "
            f"{'met' if rt >= GOAL_RT else 'NOT met'}); "
            f"peak RSS {peak[0]:.0f} MB (goal <= {GOAL_RSS_MB:.0f} MB: "
            f"{'met' if peak[0] <= GOAL_RSS_MB else 'NOT met'})"
        )
    finally:
        router.terminate()
        router.wait(5)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--scenario", action="append", default=None)
    p.add_argument("--no-node", action="store_true")
    a = p.parse_args()
    names = a.scenario or ["half-doublet", "approach"]
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    for n in names:
        bench_library(n)
    rss = _rss_mb_self()
    print(
        f"library peak RSS (this process, both runs): {rss:.0f} MB (goal <= {GOAL_RSS_MB:.0f} MB: "
        f"{'met' if rss <= GOAL_RSS_MB else 'NOT met'})"
    )
    if not a.no_node:
        for n in names:
            bench_node(n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
