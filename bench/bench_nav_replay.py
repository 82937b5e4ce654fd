"""Benchmark: the nav computer replaying recorded wires as fast as it can (one core), and
(``--latency``) the live node's IMU-sample-to-MAVLink latency in realtime mode.

    python -m bench.bench_nav_replay [--estimator ekf] [--duration 60] [--repeat 3] [--mavlink]
    python -m bench.bench_nav_replay --latency [--estimator ekf] [--duration 20]

Replay: builds a run folder from the tests' deterministic wire simulator (level flight, 200 Hz
IMU on CAN, 1 Hz RXM-RAWX, RTCM 1005/1019/1004), replays it ``--repeat`` times (best taken:
the machine is shared), prints per IMU sample: the whole replay (wall and CPU), the can.log
parsing (this reader and python-can's ``CanutilsLogReader``), the 7-frame CAN decode (the shared
``ImuCanDecoder`` with its compiled decode and with cantools' reference decode), the rest; the
real-time factor (goal >= 100x at 200 Hz IMU); per-IMU-sample cost p50/p99 inside
``NavComputer.on_imu``; the peak RSS of a replay in its own process (``python -m
nav_computer.replay``, goal <= 200 MB) and that process's start-up (imports).  ``--mavlink``
adds a udpout endpoint (to a socket nobody reads) so the MAVLink packing is in the figures.

Latency: see ``bench/bench_nav_latency.py`` (this flag runs it).  Figures, not assertions.
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from archytas.wirelog import iter_can_log
from nav_computer.drivers.can_imu import CanImuDriver
from nav_computer.replay import replay
from tests.helpers.nav_wiresim import WireSim, scenario
from tests.helpers.nav_wiresim import record_run_folder as _record

ROOT = Path(__file__).resolve().parent.parent


def _best(fn, repeat: int) -> tuple[float, float, object]:
    """(best wall s, best CPU s, last result) over ``repeat`` calls."""
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return min(walls), min(cpus), out


def _replay_process(run: Path, estimator: str, out: Path) -> tuple[float, float]:
    """Peak RSS [MB] and wall [s] of ``python -m nav_computer.replay`` in a child process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "nav_computer.replay", str(run), "--estimator", estimator,
                    "--out", str(out)], check=True, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, wall


def _import_time() -> float:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    code = ("import nav_computer.replay, nav_computer.estimators.ekf, "
            "nav_computer.estimators.complementary")
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - t0


def bench_replay(a) -> None:
    sc = scenario()
    sim = WireSim(sc)
    ev = sim.wires(a.duration)
    with tempfile.TemporaryDirectory() as d:
        run = Path(d) / "run"
        _record(run, ev, sc)
        del ev
        import importlib

        importlib.import_module(f"nav_computer.estimators.{a.estimator}")  # imports not timed
        can_log = run / "can.log"
        _, t_read, frames = _best(lambda: list(iter_can_log(can_log)), a.repeat)
        _, t_read_ref, _ = _best(lambda: list(can.io.CanutilsLogReader(str(can_log))), 1)

        def decode(fast: bool):
            drv = CanImuDriver(sc.imu.rate_hz, fast_decode=fast)
            for m in frames:
                drv.feed(m)
            return drv

        _, t_dec, _ = _best(lambda: decode(True), a.repeat)
        _, t_dec_ref, _ = _best(lambda: decode(False), 1)
        sink = None
        mav = None
        if a.mavlink:
            sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sink.bind(("127.0.0.1", 0))
            mav = [f"udpout:127.0.0.1:{sink.getsockname()[1]}"]
        wall, cpu, nc = _best(lambda: replay(run, a.estimator, Path(d) / "out", mavlink=mav),
                              a.repeat)
        rep = nc.report()
        nc.close()
        if sink is not None:
            sink.close()
        rss, proc_wall = _replay_process(run, a.estimator, Path(d) / "proc")
    t_import = _import_time()
    n = rep["wires"]["can"]["samples"]
    cost = np.array(nc.imu_cost_ns) / 1e3
    us = 1e6 / n
    print(f"estimator {a.estimator}{' + MAVLink' if a.mavlink else ''}: {a.duration:.0f} s of sim, "
          f"{n} IMU samples ({rep['wires']['can']['frames_received']} CAN frames), "
          f"{rep['fusions'].get('gnss_epochs_fused', 0)} GNSS epochs; best of {a.repeat}")
    print(
        f"replay: wall {wall:.2f} s (CPU {cpu:.2f} s) -> real-time factor {a.duration / wall:.1f}x "
        f"wall, {a.duration / cpu:.1f}x CPU (goal >= 100x)"
    )
    print(f"per IMU sample: whole replay {wall * us:.1f} us wall / {cpu * us:.1f} us CPU, of which")
    print(f"  can.log parsing   {t_read * us:6.1f} us  (python-can CanutilsLogReader: "
          f"{t_read_ref * us:.1f} us)")
    print(f"  7-frame CAN decode {t_dec * us:5.1f} us  (ImuCanDecoder with cantools' "
          f"reference decode: "
          f"{t_dec_ref * us:.1f} us)")
    print(f"  the rest          {(cpu - t_read - t_dec) * us:6.1f} us  (horizon, estimator, outputs"
          f"{', MAVLink' if a.mavlink else ''})")
    print(f"NavComputer.on_imu per sample: p50 {np.percentile(cost, 50):.1f} us, "
          f"p99 {np.percentile(cost, 99):.1f} us, mean {np.mean(cost):.1f} us")
    print(
        f"replay process (python -m nav_computer.replay): peak RSS {rss:.0f} MB (goal <= 200 MB), "
        f"wall {proc_wall:.2f} s incl. start-up; imports alone {t_import:.2f} s"
    )


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--estimator", default="ekf")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--mavlink", action="store_true")
    p.add_argument("--latency", action="store_true", help="run bench/bench_nav_latency.py")
    a, rest = p.parse_known_args()
    if a.latency:
        from bench import bench_nav_latency

        bench_nav_latency.main(["--estimator", a.estimator, *rest])
        return
    bench_replay(a)


if __name__ == "__main__":
    main()
