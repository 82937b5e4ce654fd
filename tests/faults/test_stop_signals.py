"""SIGTERM is handled like SIGINT: an emulator or the recorder stopped by the launcher, compose
(``docker stop``) or Ctrl-C ends its loop and writes its report (reports/<node>.json), as it does
at the end of a run.  Over a real Zenoh router on loopback; each process is stopped once it has
said READY on its lockstep ack key (contracts/clock.py: READY = -1)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from archytas.app.launcher import free_port
from archytas.bus.zenoh_bus import open_client
from archytas.contracts import keys
from archytas.contracts.clock import READY, Ack
from archytas.node_loop import STOPPED_BY_SIGNAL

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]

NODES = {  # node -> (module, signal, where its report says it was stopped)
    "imu_can": ("emulators.imu_can", signal.SIGTERM, "stopped"),
    "gps_receiver": ("emulators.gps_receiver", signal.SIGTERM, "loop_stopped"),
    "reference_station": ("emulators.reference_station", signal.SIGTERM, "loop_stopped"),
    "recorder": ("ground_station.recorder", signal.SIGINT, None),
    "nav_computer": ("nav_computer", signal.SIGTERM, "stopped"),
}


@pytest.fixture()
def router():
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "archytas.bus.router", "--listen", ep],
                            stdout=subprocess.PIPE, text=True)
    assert "router listening" in proc.stdout.readline()
    yield ep
    proc.terminate()
    proc.wait(5)


def test_emulators_and_recorder_write_their_report_when_stopped_by_a_signal(router, tmp_path):
    session = open_client(router)
    ready: set[str] = set()
    lock = threading.Lock()

    def on_ack(sample) -> None:
        a = Ack.decode(sample.payload.to_bytes())
        node = str(sample.key_expr).rsplit("/", 1)[-1]
        if a.sim_time_s == READY:
            with lock:
                ready.add(node)

    sub = session.declare_subscriber(keys.CLOCK_ACK_ALL, on_ack)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        can_port = s.getsockname()[1]
    env = dict(os.environ, ARCHYTAS_SCENARIO="half-doublet", ARCHYTAS_RUN_DIR=str(tmp_path),
               ARCHYTAS_ZENOH=router, ARCHYTAS_MODE="fast", CAN_INTERFACE="archytas_loopback",
               CAN_CHANNEL=f"239.74.67.{150 + os.getpid() % 50}:{can_port}",
               PYTHONPATH=str(REPO))
    procs = {}
    try:
        # GIVEN each node running and READY
        for node, (module, _, _) in NODES.items():
            procs[node] = subprocess.Popen([sys.executable, "-m", module], env=env, cwd=tmp_path,
                                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline:
            with lock:
                if ready >= set(NODES):
                    break
            assert all(p.poll() is None for p in procs.values()), "a node died while starting"
            time.sleep(0.1)
        assert ready >= set(NODES), f"not READY: {set(NODES) - ready}"
        # WHEN each is sent its signal
        for node, (_, sig, _) in NODES.items():
            procs[node].send_signal(sig)
        # THEN each ends within 10 s and has written its report saying it was stopped
        for node, (_, sig, key) in NODES.items():
            procs[node].wait(10)
            out = procs[node].stdout.read().decode(errors="replace")
            rep_path = tmp_path / "reports" / f"{node}.json"
            assert rep_path.exists(), f"{node} ({sig.name}) left no report:\n{out[-2000:]}"
            rep = json.loads(rep_path.read_text())
            if key is not None:
                assert rep[key] == STOPPED_BY_SIGNAL, node
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(5)
        sub.undeclare()
        session.close()
