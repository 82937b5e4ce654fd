"""Lockstep resume after a process restart and ack heartbeat after a router restart (
archytas/clock.py + the launcher's ProcessFaults), over a real Zenoh router on loopback.

Reference values: the clock contract (contracts/clock.py: the flight node publishes t only when
every node has acked t - LOCKSTEP_WINDOW_S; READY = -1) and the launcher's resume rule (resume
ack = the dead process's last ack + the window; an emulator silent until last ack +
restart_after_s)."""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time

import pytest

from archytas.app.launcher import Bench, ProcessFaults, free_port
from archytas.bus.zenoh_bus import open_client
from archytas.clock import LockstepClient, LockstepGate, restart_from_env
from archytas.contracts import keys
from archytas.contracts.clock import (
    ENV_DOWN_UNTIL_SIM_S,
    ENV_RESUME_SIM_S,
    LOCKSTEP_WINDOW_S,
    READY,
    Ack,
)
from archytas.contracts.faults import validate_fault
from archytas.scenario import load_scenario
from archytas.topology import ROUTER, NodeSpec

pytestmark = pytest.mark.integration


def _router(ep: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "archytas.bus.router", "--listen", ep],
                            stdout=subprocess.PIPE, text=True)
    assert "router listening" in proc.stdout.readline()
    return proc


@pytest.fixture()
def router():
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = _router(ep)
    yield ep
    proc.terminate()
    proc.wait(5)


def test_restarted_client_announces_its_resume_ack_and_releases_a_stalled_gate(router):
    flight, node = open_client(router), open_client(router)
    try:
        gate = LockstepGate(flight, ["nav_computer"], window_s=LOCKSTEP_WINDOW_S)
        # GIVEN the gate stalled at 20.0 s on a node that died (it never acks again)
        dead = LockstepClient(node, "nav_computer", heartbeat_s=0)
        dead.ack(19.5, force=True)
        gate.wait_until(20.0, stall_timeout_s=5.0)
        with pytest.raises(TimeoutError):
            gate.wait_until(20.1, stall_timeout_s=0.3)
        dead.close()
        # WHEN the restarted process's client is given the resume ack (19.5 + window)
        resumed = LockstepClient(node, "nav_computer", resume_s=19.5 + LOCKSTEP_WINDOW_S)
        # THEN it announces it instead of READY, before its first own ack, and truth flows
        # to resume + window
        assert resumed.last_acked_s == pytest.approx(20.0)
        gate.wait_until(20.5, stall_timeout_s=5.0)
        # AND acks at or below the resume time are not re-sent (rate rule from the resume time)
        resumed.ack(19.9)
        assert resumed.last_acked_s == pytest.approx(20.0)
        resumed.ack(20.2)
        assert resumed.last_acked_s == pytest.approx(20.2)
        resumed.close()
        gate.close()
    finally:
        flight.close()
        node.close()


def test_idle_client_repeats_its_last_ack_so_a_router_restart_does_not_stall(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = _router(ep)
    flight, node = open_client(ep), open_client(ep)
    seen: list[float] = []
    try:
        flight.declare_subscriber(
            keys.ack_key("imu_can"),
            lambda s: seen.append(Ack.decode(s.payload.to_bytes()).sim_time_s),
        )
        client = LockstepClient(node, "imu_can", heartbeat_s=0.2)
        deadline = time.monotonic() + 5
        while READY not in seen and time.monotonic() < deadline:
            time.sleep(0.05)
        client.ack(3.0, force=True)
        # GIVEN the router killed and restarted (the ack in flight may be lost)
        proc.kill()
        proc.wait(5)
        seen.clear()
        proc = _router(ep)
        # WHEN the node stays idle, THEN its last ack (never a newer one) reaches the flight node
        # again once the sessions have reconnected (heartbeat 0.2 s; reconnect < 1 s)
        deadline = time.monotonic() + 10
        while 3.0 not in seen and time.monotonic() < deadline:
            time.sleep(0.05)
        assert 3.0 in seen and max(seen) == 3.0
        client.close()
        # an ack put just before close may still be on its way: let it land (loopback, < 0.3 s)
        # before counting; a heartbeat after close would come within 2 periods (0.4 s)
        time.sleep(0.3)
        n = len(seen)
        time.sleep(0.5)
        assert len(seen) == n  # nothing after close
    finally:
        flight.close()
        node.close()
        proc.terminate()
        proc.wait(5)


def test_restart_env_parsing():
    assert restart_from_env({}) == (None, None)
    assert restart_from_env({ENV_RESUME_SIM_S: "20.5",
                             ENV_DOWN_UNTIL_SIM_S: "21.0"}) == (20.5, 21.0)
    assert restart_from_env({ENV_RESUME_SIM_S: "x", ENV_DOWN_UNTIL_SIM_S: ""}) == (None, None)


def test_launcher_resume_point_comes_from_the_bus_not_from_a_file(tmp_path):
    # GIVEN a fast-mode bench whose lockstep node last acked 12.34 s on the bus
    sc = load_scenario("half-doublet")
    assert sc.mode == "fast"
    bench = Bench(sc, tmp_path, specs=[ROUTER, NodeSpec("imu_can", "dummy_node", "stand-in", True)])
    fault = validate_fault("imu_can", "process_kill", 12.0, 0.0, {"restart_after_s": 2.0},
                           fault_id="k1", source="timeline")
    sup = ProcessFaults(bench, [fault], acks={"imu_can": 12.34})
    # WHEN it is killed at the launcher's clock 12.5 s with restart_after_s = 2
    env, info = sup._resume_env("imu_can", 12.5, 2.0)
    # THEN the restarted process announces 12.34 + window and stays silent until 12.34 + 2
    assert float(env[ENV_RESUME_SIM_S]) == pytest.approx(12.34 + LOCKSTEP_WINDOW_S, abs=1e-6)
    assert float(env[ENV_DOWN_UNTIL_SIM_S]) == pytest.approx(14.34, abs=1e-6)
    assert info["last_ack_sim_s"] == pytest.approx(12.34)
    # AND a node never seen acking resumes from the launcher's clock; the router gets nothing
    sup.acks.clear()
    env2, _ = sup._resume_env("imu_can", 12.5, 2.0)
    assert float(env2[ENV_RESUME_SIM_S]) == pytest.approx(12.5 + LOCKSTEP_WINDOW_S, abs=1e-6)
    assert sup._resume_env("router", 12.5, 2.0) == ({}, {})


def test_heartbeat_and_node_thread_keep_acks_in_order(router):
    """Heartbeat thread and node thread put on one publisher: no error, and the acks seen never
    go back (the heartbeat reads the newest ack under the publisher's lock)."""
    flight, node = open_client(router), open_client(router)
    seen: list[float] = []
    try:
        flight.declare_subscriber(
            keys.ack_key("gps_receiver"),
            lambda s: seen.append(Ack.decode(s.payload.to_bytes()).sim_time_s),
        )
        client = LockstepClient(node, "gps_receiver", heartbeat_s=0.01)
        stop = threading.Event()

        def acker():
            t = 0.0
            while not stop.is_set():
                t += 0.05
                client.ack(t)
                time.sleep(0.002)

        th = threading.Thread(target=acker)
        th.start()
        time.sleep(0.5)
        stop.set()
        th.join()
        client.close()
        real = [x for x in seen if x != READY]
        assert len(real) > 10 and all(b >= a for a, b in itertools.pairwise(real))
    finally:
        flight.close()
        node.close()
