"""The live node as a process: ``python -m nav_computer`` on a real Zenoh router and the loopback
CAN bus, in lockstep (the test plays the flight node's gate and the emulators' wires), exits on
Done, writes its report and CSVs -- and its CSV equals the replay of the same wires.
Reference: the clock contract (archytas/contracts/clock.py) and the horizon's ordering rule."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from archytas.app.launcher import free_port
from archytas.bus.can_bus import open_can_bus
from archytas.bus.zenoh_bus import open_client, reliable_publisher
from archytas.clock import LockstepGate
from archytas.contracts import keys
from archytas.contracts.clock import Done
from archytas.node_loop import STOPPED_BY_SIGNAL
from nav_computer.replay import replay_run
from tests.helpers.nav_wiresim import WireSim, scenario
from tests.helpers.nav_wiresim import record_run_folder as _record

pytestmark = pytest.mark.integration
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture()
def router():
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "archytas.bus.router", "--listen", ep],
                            stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert "router listening" in proc.stdout.readline()
    yield ep
    proc.terminate()
    proc.wait(5)


def _start_node(router: str, scenario: str, run: Path, channel: str,
                mode: str) -> subprocess.Popen:
    """``python -m nav_computer`` (EKF) on the router and a loopback CAN channel."""
    env = dict(os.environ, ARCHYTAS_SCENARIO=scenario, ARCHYTAS_RUN_DIR=str(run),
               ARCHYTAS_ZENOH=router, CAN_CHANNEL=channel, CAN_INTERFACE="archytas_loopback",
               ARCHYTAS_MAVLINK_PORT=str(free_port(socket.SOCK_DGRAM)), ARCHYTAS_MODE=mode,
               PYTHONPATH=REPO)
    return subprocess.Popen([sys.executable, "-m", "nav_computer", "--estimator", "ekf"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def test_live_node_runs_in_lockstep_and_matches_replay(router, tmp_path):
    sc = scenario()
    sim = WireSim(sc)
    duration = 4.0
    ev = sim.wires(duration)
    channel = f"239.74.67.1:{free_port(socket.SOCK_DGRAM)}"
    run = tmp_path / "live"
    # the wires are played with no datalink latency: the node is told so (WireSim's scenario)
    sc_file = tmp_path / "half-doublet.toml"
    text = re.sub(r"(?m)^correction_latency_s\s*=.*\n", "",
                  (Path(REPO) / "scenarios" / "half-doublet.toml").read_text())
    # and its synthetic receiver's prStdev is its code noise (no datasheet floor, as WireSim's)
    text = text.replace("[gnss]\n", "[gnss]\ncorrection_latency_s = 0.0\n", 1)
    sc_file.write_text(text.replace("[nav]\n", "[nav]\nrx_code_sigma_m = 0.0\n", 1))
    node = _start_node(router, str(sc_file), run, channel, "fast")
    session = open_client(router)
    bus = open_can_bus(channel=channel)
    try:
        gate = LockstepGate(session, ["nav_computer"], window_s=0.1)
        # GIVEN the node is subscribed (it says READY)
        assert gate.wait_ready(30.0) == []
        ubx_pub = reliable_publisher(session, keys.ROVER_UBX)
        rtcm_pub = reliable_publisher(session, keys.BASE_RTCM3)
        # the GNSS sources ack how far they have published, as the emulators do (the node caps
        # its fusion horizon with these acks: nav_computer.horizon rule 6)
        from archytas.clock import LockstepClient

        sources = [LockstepClient(session, "gps_receiver"), LockstepClient(session,
                                                                           "reference_station")]
        # WHEN the wires are played in lockstep: each sample only once the node has acked
        # t - 0.1 s (the flight node's rule)
        for t, wire, payload in ev:
            if wire == "can":
                if t - sim.t0 >= gate.window_s - 1e-9:  # READY clears the first window only
                    gate.wait_until(t - sim.t0, stall_timeout_s=30.0)
                bus.send(payload)
                for src in sources:  # everything up to this sample time has been published
                    src.ack(t - sim.t0)
            elif wire == "ubx":
                ubx_pub.put(payload)
            else:
                rtcm_pub.put(payload)
        done = session.declare_publisher(keys.CLOCK_DONE)
        deadline = time.monotonic() + 60
        while node.poll() is None and time.monotonic() < deadline:
            done.put(Done(duration).encode())
            try:
                node.wait(0.2)
            except subprocess.TimeoutExpired:
                pass
        out = node.stdout.read()
        # THEN it exits 0 with its report, having processed everything, nothing late
        assert node.returncode == 0, out
        rep = json.loads((run / "reports" / "nav_computer.json").read_text())
        assert rep["wires"]["can"]["samples"] == int(duration * 200)
        assert rep["wires"]["ubx"]["frames_accepted"] == int(duration)
        assert sum(rep["horizon"]["late"].values()) == 0
        assert rep["reproducible_by_replay"] is True
        assert rep["fusions"]["gnss_epochs_fused"] == int(duration)
        # AND the replay of the same wires gives the same bytes
        rec = tmp_path / "recorded"
        _record(rec, ev, sc)
        replayed = replay_run(rec, "ekf", tmp_path / "replay")
        assert (run / "nav_ekf.csv").read_bytes() == replayed.read_bytes()
    finally:
        if node.poll() is None:
            node.kill()
            node.wait(5)
        bus.shutdown()
        session.close()


def test_sigterm_writes_the_report_and_keeps_the_csv(router, tmp_path):
    """SIGTERM is how the launcher stops a node: it must end the run like Ctrl-C (report
    written, CSVs flushed), not kill it mid-write.  Reference: POSIX default action of SIGTERM is
    termination without cleanup -- what the node did before it handled the signal."""
    import signal

    sc = scenario()
    sim = WireSim(sc)
    ev = sim.wires(3.0)
    channel = f"239.74.67.1:{free_port(socket.SOCK_DGRAM)}"
    run = tmp_path / "live"
    node = _start_node(router, "half-doublet", run, channel, "realtime")
    session = open_client(router)
    bus = open_can_bus(channel=channel)
    try:
        gate = LockstepGate(session, ["nav_computer"], window_s=0.1)
        assert gate.wait_ready(30.0) == []
        ubx_pub = reliable_publisher(session, keys.ROVER_UBX)
        rtcm_pub = reliable_publisher(session, keys.BASE_RTCM3)
        # GIVEN 3 s of wires played (realtime mode: no lockstep)
        for _, wire, payload in ev:
            if wire == "can":
                bus.send(payload)
                time.sleep(0.0005)
            elif wire == "ubx":
                ubx_pub.put(payload)
            else:
                rtcm_pub.put(payload)
        time.sleep(1.0)
        # WHEN the node gets SIGTERM
        node.send_signal(signal.SIGTERM)
        out, _ = node.communicate(timeout=30)
        # THEN it exits 0 after writing its report, and the CSV holds the rows it reports
        assert node.returncode == 0, out
        rep = json.loads((run / "reports" / "nav_computer.json").read_text())
        assert rep["wires"]["can"]["samples"] > 0
        assert rep["stopped"] == STOPPED_BY_SIGNAL
        rows = (run / "nav_ekf.csv").read_text().count("\n") - 1
        assert rep["nav_rows"] == rows
    finally:
        if node.poll() is None:
            node.kill()
            node.wait(5)
        bus.shutdown()
        session.close()
