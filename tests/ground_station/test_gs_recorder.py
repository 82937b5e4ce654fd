"""The recorder node for real: a Zenoh router on loopback, the recorder as its own process, a
test-side flight clock (LockstepGate) publishing truth, UBX, RTCM 3 and CAN; the run folder must
hold exactly what was sent, in order, readable by the wirelog readers."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import can
import pytest
import zenoh
from pyubx2 import GET, UBXMessage

from archytas import wirelog
from archytas.bus.can_bus import open_can_bus
from archytas.bus.zenoh_bus import open_client, reliable_publisher, router_config
from archytas.clock import LockstepGate
from archytas.contracts import keys
from archytas.contracts.clock import Done
from archytas.contracts.truth import encode_truth

REPO = Path(__file__).resolve().parents[2]
RTCM_1005 = bytes.fromhex("d300133ed7d30202980edeef34b4bd62ac0941986f33360b98")


def _free(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def _recorder(run_dir: Path):
    """A Zenoh router on loopback, the recorder as its own process writing into ``run_dir``, and
    a client session; yields (session, CAN channel, the recorder's process); everything stopped
    on the way out."""
    ep = f"tcp/127.0.0.1:{_free()}"
    router = zenoh.open(router_config(ep))
    channel = f"239.74.67.{200 + os.getpid() % 50}:{_free(socket.SOCK_DGRAM)}"
    env = dict(os.environ, ARCHYTAS_SCENARIO="half-doublet", ARCHYTAS_RUN_DIR=str(run_dir),
               ARCHYTAS_ZENOH=ep, ARCHYTAS_MODE="fast", CAN_INTERFACE="archytas_loopback",
               CAN_CHANNEL=channel, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.recorder"], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    session = open_client(ep)
    try:
        yield session, channel, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
        session.close()
        router.close()


@pytest.mark.integration
def test_recorder_records_every_wire(tmp_path, truth_sample):
    _truth = truth_sample  # the same synthetic samples as the wirelog round trip

    with _recorder(tmp_path) as (session, channel, proc):
        bus = open_can_bus("archytas_loopback", channel)
        try:
            gate = LockstepGate(session, ["recorder"])
            assert gate.wait_ready(30.0) == [], "recorder never said READY"
            pubs = {k: reliable_publisher(session, k) for k in (keys.TRUTH, keys.ROVER_UBX,
                                                                keys.BASE_RTCM3)}
            truths, ubx, rtcm, frames = [], [], [], []
            t0 = 1_450_000_000.0
            for k in range(200):
                s = _truth(k)
                if s.t_s >= gate.window_s:  # the first window goes out before any ack
                    gate.wait_until(s.t_s)
                payload = encode_truth(s)
                truths.append(payload)
                pubs[keys.TRUTH].put(payload)
                m = can.Message(timestamp=t0 + s.t_s, arbitration_id=0x120, is_extended_id=False,
                                data=bytes([k % 256, 1, 2, 3]))
                frames.append(m)
                bus.send(m)
                if k % 20 == 0:
                    f = UBXMessage("NAV", "NAV-PVT", GET, iTOW=k * 5, numSV=8).serialize()
                    ubx.append(f)
                    pubs[keys.ROVER_UBX].put(f)
                if k % 50 == 0:
                    rtcm.append(RTCM_1005)
                    pubs[keys.BASE_RTCM3].put(RTCM_1005)
            final = _truth(199).t_s
            session.put(keys.CLOCK_DONE, Done(final).encode())
            out, _ = proc.communicate(timeout=30)
            assert proc.returncode == 0, out.decode(errors="replace")
        finally:
            bus.shutdown()
    assert list(wirelog.iter_truth_bin(tmp_path / "truth.bin")) == truths
    assert list(wirelog.iter_ubx_frames(tmp_path / "rover.ubx")) == ubx
    assert list(wirelog.iter_rtcm_frames(tmp_path / "base.rtcm3")) == rtcm
    got = list(wirelog.iter_can_log(tmp_path / "can.log"))
    assert [bytes(g.data) for g in got] == [bytes(f.data) for f in frames]
    assert all(abs(g.timestamp - f.timestamp) <= 1e-6 for g, f in zip(got, frames, strict=False))
    rep = json.loads((tmp_path / "reports" / "recorder.json").read_text())
    assert rep["wires"]["truth"]["samples"] == 200 and rep["wires"]["can"]["frames"] == 200


@pytest.mark.integration
def test_recorder_waits_for_a_gnss_source_behind_the_final_truth(tmp_path, truth_sample):
    """GIVEN a lockstep GNSS source (``gps_receiver``: it has said READY) still behind when the
    flight clock says Done (the lockstep lets it trail the truth by the 0.5 s window), WHEN it
    publishes its last UBX frame 1.5 s of wall time after Done (three times the recorder's
    0.5 s quiet drain) and then acks the final time, THEN the recorder has written that frame:
    it ends on the source's ack of the final time, not on a wall-time quiet alone.  Before, it
    left after 0.5 s of quiet and lost the last rover epoch (the vcan0 tier at host load 16-21:
    25 of 33 UBX frames, docs/socketcan.md)."""
    import time

    from archytas.contracts.clock import READY, Ack

    with _recorder(tmp_path) as (session, _channel, proc):
        gate = LockstepGate(session, ["recorder"])
        assert gate.wait_ready(30.0) == [], "recorder never said READY"
        ubx_pub = reliable_publisher(session, keys.ROVER_UBX)
        ack_pub = reliable_publisher(session, keys.ack_key("gps_receiver"))
        ack_pub.put(Ack("gps_receiver", READY).encode())
        truth_pub = reliable_publisher(session, keys.TRUTH)
        for k in range(20):
            s = truth_sample(k)
            if s.t_s >= gate.window_s:
                gate.wait_until(s.t_s)
            truth_pub.put(encode_truth(s))
        final = truth_sample(19).t_s
        session.put(keys.CLOCK_DONE, Done(final).encode())
        time.sleep(1.5)  # the source behind: three quiet drains
        last = UBXMessage("NAV", "NAV-PVT", GET, iTOW=1000, numSV=8).serialize()
        ubx_pub.put(last)
        ack_pub.put(Ack("gps_receiver", final).encode())
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out.decode(errors="replace")
    assert list(wirelog.iter_ubx_frames(tmp_path / "rover.ubx")) == [last]
