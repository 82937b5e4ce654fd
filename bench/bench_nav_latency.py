"""Benchmark: realtime IMU-sample-to-MAVLink latency of the live nav computer (p99 goal
<= 5 ms).

    python -m bench.bench_nav_latency [--estimator ekf] [--duration 20] [--rate 200]
    python -m bench.bench_nav_replay --latency ...   (the same)

What runs where (three processes' worth of work, as in a bench run):
- a child process is the nav computer: ``nav_computer.live.LiveLoop`` (the live node's CAN
  reader thread + one processing thread) around a ``NavComputer`` on a private loopback CAN
  channel, MAVLink ``udpout`` to this process; its GNSS wires (rover RXM-RAWX, base RTCM 3) are
  enqueued at their wall time as the Zenoh callbacks would (no router: the bench measures the
  nav computer, not Zenoh);
- this process plays the IMU: the seven frames of each sample sent on the loopback CAN bus,
  wall-paced at ``--rate`` from a common start time, and the GCS: a pymavlink ``udpin`` socket
  read by a thread that stamps each datagram on arrival.

Latency of a sample = arrival of the first GLOBAL_POSITION_INT (and of the first ATTITUDE) whose
``time_boot_ms`` is that sample's sim time, minus the send time of the sample's last CAN frame
(the sample exists only then; the figure from its first frame is printed too).  Both clocks are
``time.perf_counter`` (CLOCK_MONOTONIC, common to the processes' threads here).  GLOBAL_POSITION_INT
goes out at 50 Hz, so one sample in four is measured.  Figures, not assertions.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

os.environ.setdefault("MAVLINK20", "1")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sleep_until(t: float) -> None:
    while True:
        left = t - time.perf_counter()
        if left <= 0:
            return
        time.sleep(left - 0.0005 if left > 0.001 else 0.0)


# ------------------------------------------------------------------ the nav computer (child)


def child(a) -> int:
    from archytas.bus.can_bus import open_can_bus
    from nav_computer.core import NavComputer
    from nav_computer.live import LiveLoop
    from tests.helpers.nav_wiresim import WireSim, scenario

    sc = scenario()
    sim = WireSim(sc)
    gnss = [(t, w, p) for t, w, p in sim.wires(a.duration + 1.0, imu_rate_hz=a.rate)
            if w != "can"]
    nc = NavComputer(sc, a.estimator, Path(a.out), mavlink_endpoints=[f"udpout:127.0.0.1:{a.port}"])
    bus = open_can_bus(channel=a.channel)
    loop = LiveLoop(nc, bus)
    loop.start()
    print("ready", flush=True)
    start = float(sys.stdin.readline())  # the parent's perf_counter at sim t0

    def gnss_feeder() -> None:  # the Zenoh callbacks' part: bytes enqueued at their wall time
        for t, wire, payload in gnss:
            _sleep_until(start + (t - sim.t0))
            if loop.stop_event.is_set():
                return
            loop.enqueue("ubx" if wire == "ubx" else "rtcm", payload)

    feeder = threading.Thread(target=gnss_feeder, daemon=True)
    feeder.start()
    end = start + a.duration + 0.5
    while time.perf_counter() < end:
        loop.step(timeout=0.01)
    loop.stop()
    nc.finish()
    rep = nc.report()
    nc.close()
    bus.shutdown()
    cost = np.array(nc.imu_cost_ns) / 1e3
    print(json.dumps({"samples": rep["wires"]["can"]["samples"],
                      "rejected": rep["wires"]["can"]["frames_rejected"],
                      "late": rep["horizon"]["late"], "queue_dropped": dict(loop.dropped),
                      "on_imu_p50_us": float(np.percentile(cost, 50)),
                      "on_imu_p99_us": float(np.percentile(cost, 99)),
                      "mavlink_sent": rep["mavlink_sent"]}), flush=True)
    return 0


# ------------------------------------------------------------------ IMU + GCS (parent)


def parent(a) -> int:
    from pymavlink import mavutil

    from archytas.bus.can_bus import open_can_bus
    from tests.helpers.nav_wiresim import WireSim, scenario

    sc = scenario()
    sim = WireSim(sc)
    n = int(round(a.duration * a.rate))
    samples = [sim.imu_frames(sim.t0 + k / a.rate) for k in range(1, n + 1)]
    port = _free_port()
    channel = f"239.74.67.1:{_free_port()}"
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    got: list[tuple[float, str, int]] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            m = gcs.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"], blocking=True,
                               timeout=0.05)
            if m is not None:
                got.append((time.perf_counter(), m.get_type(), int(m.time_boot_ms)))

    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen(
            [sys.executable, __file__, "--child", "--estimator", a.estimator, "--duration",
             str(a.duration), "--rate", str(a.rate), "--port", str(port), "--channel", channel,
             "--out", d], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        assert proc.stdout.readline().strip() == "ready"
        bus = open_can_bus(channel=channel)
        th = threading.Thread(target=reader, daemon=True)
        th.start()
        start = time.perf_counter() + 0.5
        proc.stdin.write(f"{start!r}\n")
        proc.stdin.flush()
        sent_first = np.zeros(n + 1)
        sent_last = np.zeros(n + 1)
        late_send = []
        for k in range(1, n + 1):
            t_due = start + k / a.rate
            _sleep_until(t_due)
            frames = samples[k - 1]
            sent_first[k] = time.perf_counter()
            late_send.append(sent_first[k] - t_due)
            for f in frames:
                bus.send(f)
            sent_last[k] = time.perf_counter()
        time.sleep(0.5)
        out, _ = proc.communicate(timeout=30)
        stop.set()
        th.join(1.0)
        bus.shutdown()
        gcs.close()
    child_rep = json.loads(out.strip().splitlines()[-1])
    step_ms = 1000.0 / a.rate
    print(f"estimator {a.estimator}: {a.duration:.0f} s realtime at {a.rate:.0f} Hz "
          f"({n} samples sent; nav processed {child_rep['samples']}, late {child_rep['late']}, "
          f"queue drops {child_rep['queue_dropped']})")
    print(f"IMU send pacing: late by p50 {np.percentile(late_send, 50) * 1e3:.3f} ms, "
          f"p99 {np.percentile(late_send, 99) * 1e3:.3f} ms")
    for kind in ("GLOBAL_POSITION_INT", "ATTITUDE"):
        first: dict[int, float] = {}
        for t_rx, typ, ms in got:
            if typ == kind:
                k = int(round(ms / step_ms))
                first.setdefault(k, t_rx)
        ks = [k for k in first if 1 <= k <= n and sent_last[k] > 0]
        lat = np.array([first[k] - sent_last[k] for k in ks]) * 1e3
        lat0 = np.array([first[k] - sent_first[k] for k in ks]) * 1e3
        if lat.size == 0:
            print(f"{kind}: none received")
            continue
        print(f"{kind}: {lat.size} samples measured; latency from the sample's last CAN frame "
              f"p50 {np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
              f"max {lat.max():.2f} ms (from its first frame: p50 {np.percentile(lat0, 50):.2f}, "
              f"p99 {np.percentile(lat0, 99):.2f} ms) -- goal p99 <= 5 ms")
    print(f"nav computer on_imu (processing only): p50 {child_rep['on_imu_p50_us']:.0f} us, "
          f"p99 {child_rep['on_imu_p99_us']:.0f} us")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--estimator", default="ekf")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--channel", default="", help=argparse.SUPPRESS)
    p.add_argument("--out", default="", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    return child(a) if a.child else parent(a)


if __name__ == "__main__":
    sys.exit(main())
