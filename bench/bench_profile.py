"""Whole bench in fast mode, node by node: CPU seconds per simulated second and peak RSS.

    python -m bench.bench_profile [SCENARIO] [--duration S] [--seed N] [--label L]
                                  [--py-spy] [--top N] [--out bench/results/profile.md]

Runs the scenario once through the launcher (``archytas run``, no evaluation, no replays'
figures), samples every node's user+system CPU seconds (``/proc/<pid>/stat``) and its peak
resident set (``VmHWM`` in ``/proc/<pid>/status``) until it exits, and prints per node: CPU-s,
CPU-s per sim-s, the share of the total, and the peak RSS (goal <= 200 MB a process).  The whole
bench's wall-clock ratio (sim s / wall s) is the launcher's own figure, start-up included.

``--py-spy`` also attaches ``py-spy record`` (sampling, 100 Hz, all threads, native frames off)
to every node as it starts and lists each node's hottest functions by own time (leaf frames);
py-spy slows the nodes a little, so take the CPU table from a run without it.

The table is appended to ``--out`` (markdown) under ``--label`` with the date, so "before" and
"after" figures sit side by side; the machine is shared, so compare runs made close together.
"""

from __future__ import annotations

import argparse
import collections
import datetime as dt
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from archytas.app import launcher

ROOT = Path(__file__).resolve().parent.parent


def _status_kb(pid: int, key: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class _Sampler:
    """Wraps ``Bench.sample_cpu`` (called by the launcher every 0.05-0.1 s) to also read each
    node's peak RSS; wraps ``Bench._spawn`` to attach py-spy when asked."""

    def __init__(self, spy_dir: Path | None):
        self.rss_kb: dict[str, int] = {}
        self.spy_dir = spy_dir
        self.spies: list[tuple[str, subprocess.Popen, Path]] = []
        self.calls = 0
        # (node, tid) -> (thread name, CPU s): the last reading of every thread
        self.threads: dict[tuple[str, int], tuple[str, float]] = {}
        self._tick = os.sysconf("SC_CLK_TCK")
        self._orig_sample = launcher.Bench.sample_cpu
        self._orig_spawn = launcher.Bench._spawn

    def sample_threads(self, node: str, pid: int) -> None:
        """Every thread's user+system CPU s (``/proc/<pid>/task/<tid>/stat``), by name: Zenoh's
        runtime threads (Rust) apart from the Python ones."""
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            return
        for tid in tids:
            try:
                raw = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            except OSError:
                continue
            name = raw[raw.index("(") + 1:raw.rindex(")")]
            f = raw[raw.rindex(")") + 2:].split()
            self.threads[(node, int(tid))] = (name, (int(f[11]) + int(f[12])) / self._tick)

    def by_thread(self, node: str) -> list[tuple[str, float]]:
        """CPU s per thread name of one node (threads of one name summed), largest first."""
        acc: collections.Counter[str] = collections.Counter()
        for (n, _tid), (name, sec) in self.threads.items():
            if n == node:
                acc[name] += sec
        return sorted(acc.items(), key=lambda kv: -kv[1])

    def __enter__(self) -> _Sampler:
        sampler = self

        def sample_cpu(bench) -> None:
            sampler._orig_sample(bench)
            sampler.calls += 1
            for c in bench.children:
                hwm = _status_kb(c.proc.pid, "VmHWM")
                if hwm is not None:
                    sampler.rss_kb[c.spec.name] = max(sampler.rss_kb.get(c.spec.name, 0), hwm)
                if sampler.calls % 4 == 0:
                    sampler.sample_threads(c.spec.name, c.proc.pid)

        def spawn(bench, spec, *args, **kw):
            child = sampler._orig_spawn(bench, spec, *args, **kw)
            if sampler.spy_dir is not None:
                out = sampler.spy_dir / f"{spec.name}.txt"
                p = subprocess.Popen(  # noqa: S603 -- py-spy from the venv on our own child
                    [shutil.which("py-spy") or "py-spy", "record", "--pid", str(child.proc.pid),
                     "--rate", "100", "--format", "raw", "--threads", "--nonblocking",
                     "--output", str(out)],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                sampler.spies.append((spec.name, p, out))
            return child

        launcher.Bench.sample_cpu = sample_cpu  # type: ignore[method-assign]
        launcher.Bench._spawn = spawn  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc) -> None:
        launcher.Bench.sample_cpu = self._orig_sample  # type: ignore[method-assign]
        launcher.Bench._spawn = self._orig_spawn  # type: ignore[method-assign]
        for _, p, _ in self.spies:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.terminate()
                p.wait(5)


def yardstick_s() -> float:
    """CPU s of a fixed pure-Python loop (best of 3): how fast a CPU second is right now.  On
    a shared machine a process's CPU seconds for the same work grow with the load (caches,
    hyper-threads), so runs are compared with their CPU divided by this (both arms of a pair
    measured the same way)."""
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        x = 0
        for i in range(2_000_000):
            x += i * i
        best = min(best, time.process_time() - t0)
    return best


def _frame_name(frame: str) -> str:
    # py-spy raw frames: "function (path/to/module.py:line)"; keep the function and the file
    # relative to the venv / repository so the table stays readable
    name, _, loc = frame.partition(" (")
    loc = loc.rstrip(")")
    path, _, _line = loc.rpartition(":")
    for marker in ("site-packages/", str(ROOT) + "/", "/lib/python3.11/"):
        if marker in path:
            path = path.split(marker, 1)[1]
            break
    return f"{name} ({path})" if path else name


def top_functions(raw: Path, n: int) -> tuple[int, list[tuple[str, int]], int]:
    """(samples, the ``n`` hottest leaf functions with their samples, idle samples) of one
    py-spy raw file.  A sample whose leaf is a wait (select, sleep, lock acquire, zenoh's recv)
    counts as idle: with ``--nonblocking`` py-spy also samples threads that are blocked."""
    own: collections.Counter[str] = collections.Counter()
    total = idle = 0
    idle_leaves = ("select (", "poll (", "sleep", "acquire", "wait (", "recv (", "recv_into (",
                   "recvfrom (", "accept (", "_wait_for_tstate_lock", "epoll", "recvmsg (")
    try:
        lines = raw.read_text().splitlines()
    except OSError:
        return 0, [], 0
    for line in lines:
        stack, _, count = line.rpartition(" ")
        try:
            k = int(count)
        except ValueError:
            continue
        frames = stack.split(";")
        leaf = frames[-1]
        total += k
        if any(m in leaf for m in idle_leaves):
            idle += k
            continue
        own[_frame_name(leaf)] += k
    return total, own.most_common(n), idle


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("scenario", nargs="?", default="approach")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--label", default="run")
    p.add_argument("--py-spy", action="store_true", dest="py_spy")
    p.add_argument("--top", type=int, default=8)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "profile.md")
    p.add_argument("--no-write", action="store_true")
    p.add_argument("--replays", action="store_true",
                   help="also run the scenario's nav.replays after the bench (as `archytas run`)")
    p.add_argument("--keep", type=Path, default=None,
                   help="keep the run folder (and py-spy's raw stacks) in this new folder")
    a = p.parse_args()
    yard0 = yardstick_s()
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = a.keep if a.keep is not None else Path(tmp_dir)
        spy_dir = tmp / "spy" if a.py_spy else None
        if spy_dir is not None:
            spy_dir.mkdir(parents=True)
        orig_replays = launcher.run_replays
        if not a.replays:  # the bench's own processes only: the replays are bench_nav_replay's
            launcher.run_replays = lambda *args, **kw: {}
        with _Sampler(spy_dir) as s:
            t0 = time.perf_counter()
            rep = launcher.run(a.scenario, tmp / "run",
                               {"duration_s": a.duration, "seed": a.seed},
                               progress=False, evaluate=False)
            wall = time.perf_counter() - t0
        launcher.run_replays = orig_replays
        spies = [(name, out) for name, _, out in s.spies]
        profiles = {name: top_functions(out, a.top) for name, out in spies}
    yard = (yard0 + yardstick_s()) / 2
    sim = float(rep.get("sim_duration_s") or 0.0)
    whole = wall
    wall = float(rep.get("wall_s") or wall)  # the bench itself; the replays come after it
    load = os.getloadavg()[0]
    cpu: dict[str, float] = rep.get("cpu_s", {})
    total = sum(cpu.values())
    nodes = rep.get("nodes", {})
    imu = nodes.get("imu_can", {})
    can_rx = ((nodes.get("nav_computer", {}).get("wires") or {}).get("can") or {})
    sent, got = imu.get("frames_sent"), can_rx.get("frames_received")
    rows = [
        f"### {a.label} ({dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
        f"`{a.scenario}`{' under py-spy' if a.py_spy else ''})",
        "",
        f"sim {sim:.1f} s in {wall:.1f} s wall (launcher start-up to the last node's exit; "
        f"the scenario's replays after it: {whole - wall:.1f} s; no evaluation; load average "
        f"{load:.1f} at the end): **{sim / wall if wall else 0:.1f}x real time**; "
        f"CPU {total:.1f} s = **{total / sim if sim else 0:.3f} CPU-s per sim-s**; "
        f"CAN frames sent {sent}, received by the nav computer {got}; yardstick (a fixed "
        f"Python loop, before and after) {1000 * yard:.0f} CPU-ms: CPU / yardstick = "
        f"**{total / yard:.0f}**",
        "",
        "| node | CPU s | CPU-s per sim-s | share | peak RSS MB |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, sec in sorted(cpu.items(), key=lambda kv: -kv[1]):
        rss = s.rss_kb.get(name)
        rows.append(f"| {name} | {sec:.2f} | {sec / sim if sim else 0:.4f} | "
                    f"{100 * sec / total if total else 0:.0f} % | "
                    f"{rss / 1024 if rss else float('nan'):.0f} |")
    rows.append(f"| **total** | {total:.2f} | {total / sim if sim else 0:.4f} | 100 % | |")
    rows += ["", "CPU s by thread (sampled every ~0.3 s, so a little under the totals; "
             "the name is the OS thread's: Python 3.11 threads keep the process's (`python*`, "
             "summed), the others are Zenoh's runtime, in Rust, and JSBSim's):", ""]
    for name in sorted(cpu, key=lambda n: -cpu[n]):
        parts = [f"{t} {sec:.1f}" for t, sec in s.by_thread(name) if sec >= 0.05]
        rows.append(f"- {name}: {', '.join(parts) or '-'}")
    for name, (n_samples, top, idle) in sorted(profiles.items()):
        if not n_samples:
            continue
        busy = n_samples - idle
        rows += ["", f"{name}: {n_samples} samples, {busy} busy; hottest own time (% of busy):",
                 ""]
        rows += [f"- {100 * k / busy if busy else 0:4.1f} % {fn}" for fn, k in top]
    text = "\n".join(rows) + "\n"
    print(text)
    if not a.no_write:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        head = "" if a.out.exists() else (
            "# Whole bench, node by node (`python -m bench.bench_profile`)\n\n"
            "Generated; each section is one run, newest last.\n\n")
        with a.out.open("a") as fh:
            fh.write(head + text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
