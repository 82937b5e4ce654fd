"""The flight node as a process over a real Zenoh router on loopback: realtime pacing, the
lockstep hold in fast mode, and a clean stop on SIGTERM."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from archytas.app.launcher import free_port
from archytas.bus.zenoh_bus import open_client
from archytas.clock import LockstepClient
from archytas.contracts import keys
from archytas.contracts.clock import LOCKSTEP_WINDOW_S, Done
from archytas.contracts.truth import decode_truth

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]
DT = 1.0 / 200.0


@pytest.fixture()
def router():
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "archytas.bus.router", "--listen", ep],
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    assert "router listening" in proc.stdout.readline()
    yield ep
    proc.terminate()
    proc.wait(5)


def _node(
    router: str, run_dir: Path, mode: str, duration_s: float, lockstep: str
) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "emulators.flight_dynamics",
            "--scenario",
            "half-doublet",
            "--run-dir",
            str(run_dir),
            "--zenoh",
            router,
            "--mode",
            mode,
            "--duration",
            str(duration_s),
            "--lockstep-nodes",
            lockstep,
            "--ready-timeout",
            "30",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


class _Listener:
    """Truth and Done as the test sees them (callbacks only queue; the test thread acts)."""

    def __init__(self, session):
        self.q: queue.Queue = queue.Queue()
        self.done = threading.Event()
        self.final: Done | None = None
        self._subs = [
            session.declare_subscriber(keys.TRUTH, self._on_truth),
            session.declare_subscriber(keys.CLOCK_DONE, self._on_done),
        ]

    def _on_truth(self, sample) -> None:
        self.q.put((time.monotonic(), decode_truth(sample.payload.to_bytes()).t_s))

    def _on_done(self, sample) -> None:
        self.final = Done.decode(sample.payload.to_bytes())
        self.done.set()

    def drain(self) -> list[tuple[float, float]]:
        out = []
        while True:
            try:
                out.append(self.q.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def test_realtime_mode_keeps_sim_time_on_the_wall_clock(router, tmp_path):
    session = open_client(router)
    lis = _Listener(session)
    duration = 4.0
    proc = _node(router, tmp_path, "realtime", duration, "")
    try:
        assert lis.done.wait(60), "no Done from the flight node"
        rc, out = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        lis.close()
        session.close()
    assert rc == 0, out
    got = lis.drain()
    wall = np.array([w for w, _ in got])
    sim = np.array([t for _, t in got])
    # nothing lost, in order: 200 Hz of sim time
    assert len(sim) == int(duration * 200) + 1
    assert np.allclose(np.diff(sim), DT, atol=1e-9)
    # paced: the offset wall - sim drifts by less than 1 % of the elapsed time (medians of the
    # first and last 0.5 s, so that delivery jitter on a loaded machine does not count)
    lag = wall - sim
    first, last = np.median(lag[sim < 0.5]), np.median(lag[sim > duration - 0.5])
    assert abs(last - first) <= 0.01 * (duration - 0.5)
    assert len(sim) / (wall[-1] - wall[0]) >= 200 * 0.99
    assert lis.final.final_sim_time_s == pytest.approx(duration)
    rep = json.loads((tmp_path / "reports" / "flight_dynamics.json").read_text())
    assert rep["samples"] == len(sim) and 0.98 < rep["realtime_factor"] < 1.01
    assert len((tmp_path / "truth.csv").read_text().splitlines()) == len(sim) + 1


def test_fast_mode_waits_for_the_slowest_lockstep_node(router, tmp_path):
    session = open_client(router)
    lis = _Listener(session)
    client = LockstepClient(session, "fake_node")  # says READY until it acks
    duration, hold = 3.0, 1.0
    proc = _node(router, tmp_path, "fast", duration, "fake_node")
    try:
        # GIVEN a node that processes (acks) truth only up to t = hold
        first = lis.q.get(timeout=60)  # started (JSBSim trimmed, READY seen)
        lis.q.put(first)
        max_t = -1.0
        while True:
            try:
                _, t = lis.q.get(timeout=1.5)  # quiet for 1.5 s: the clock is holding
            except queue.Empty:
                break
            max_t = max(max_t, t)
            if t <= hold + 1e-9:
                client.ack(t, force=abs(t - hold) < 1e-9)
            assert t <= hold + LOCKSTEP_WINDOW_S + 1e-9  # THEN truth never leads by more
        assert max_t == pytest.approx(hold + LOCKSTEP_WINDOW_S, abs=1e-9)
        assert not lis.done.is_set()
        # WHEN the node catches up, the run completes with nothing dropped
        seen = round(max_t / DT) + 1
        client.ack(max_t, force=True)
        deadline = time.monotonic() + 60
        expected = int(duration * 200) + 1
        while seen < expected and time.monotonic() < deadline:
            try:
                _, t = lis.q.get(timeout=0.2)
            except queue.Empty:
                continue
            seen += 1
            client.ack(t, force=True)
        assert lis.done.wait(10)
        rc, out = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()
        lis.close()
        session.close()
    assert rc == 0, out
    assert seen == expected and lis.q.empty()  # all of them, and no more
    assert lis.final is not None and lis.final.final_sim_time_s == pytest.approx(duration)
    assert len((tmp_path / "truth.csv").read_text().splitlines()) == seen + 1


def test_sigterm_stops_cleanly_with_done_and_report(router, tmp_path):
    session = open_client(router)
    lis = _Listener(session)
    proc = _node(router, tmp_path, "realtime", 600.0, "")
    try:
        lis.q.get(timeout=60)  # running
        proc.send_signal(signal.SIGTERM)
        rc, out = _finish(proc)
        assert lis.done.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
        lis.close()
        session.close()
    assert rc == 0, out
    assert lis.final.reason == "stopped"
    rep = json.loads((tmp_path / "reports" / "flight_dynamics.json").read_text())
    assert rep["reason"] == "stopped" and rep["samples"] >= 1
