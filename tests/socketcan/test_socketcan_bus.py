"""The bench's SocketCAN bus on a real kernel CAN stack (vcan0): buffer, drops, clock, errors.

GIVEN a vcan0 (a host with the vcan module, or inside scripts/vcan-uml), WHEN frames are sent
without being read, THEN the sized receive buffer holds the lockstep's worst case and an undersized
one's losses are counted exactly; received frames carry the IMU sample time as on the loopback
transport; the interface going down and up costs one counted error and no busy loop; another
node's frames and error frames are ignored by the IMU driver and counted.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import time

import can
import pytest

from archytas.bus.can_bus import (
    RCVBUF_HOLD_S,
    BenchSocketcanBus,
    SampleClock,
    make_error_frame,
    open_can_bus,
)
from archytas.contracts import imu_can as wire
from nav_computer.drivers.can_imu import CanImuDriver
from tests.helpers.vcan import CHANNEL

pytestmark = pytest.mark.socketcan
IP = shutil.which("ip") or "/usr/sbin/ip"
CANGEN = shutil.which("cangen") or "/usr/bin/cangen"
T0_S = 1_404_000_000.0  # an arbitrary GPS time (2024), a multiple of the sample interval


def _imu_frames(n: int, rate_hz: float = 200.0, t0_s: float = T0_S) -> list[can.Message]:
    enc = wire.ImuFrameEncoder()
    out: list[can.Message] = []
    for k in range(n):
        s = wire.ImuWireSample(sample_time_s=t0_s + k / rate_hz, accel_body_mps2=(0.1, 0.2, -9.8),
                               gyro_body_radps=(0.01, 0.02, 0.03), incl_roll_rad=0.01,
                               incl_pitch_rad=0.02, heading_rad=1.0, rate_hz=int(rate_hz))
        out.extend(enc.encode(s, k % wire.COUNTER_MODULUS))
    return out


def _drain(bus: can.BusABC, quiet_s: float = 0.3) -> list[can.Message]:
    got = []
    while (m := bus.recv(quiet_s)) is not None:
        got.append(m)
    return got


@pytest.fixture
def pair():
    tx = open_can_bus("socketcan", CHANNEL, receive=False)
    rx = open_can_bus("socketcan", CHANNEL)
    yield tx, rx
    rx.shutdown()
    tx.shutdown()


def test_sized_buffer_holds_the_lockstep_worst_case_and_counts_no_drop(pair):
    # GIVEN the default receive buffer (RCVBUF_HOLD_S of frames at 400 Hz, 2.4 s)
    tx, rx = pair
    assert isinstance(rx, BenchSocketcanBus)
    n = int(400 * wire.FRAMES_PER_SAMPLE * RCVBUF_HOLD_S)  # 6720 frames, nobody reading
    sent = 0
    for i in range(n):
        tx.send(can.Message(arbitration_id=0x7A0, data=i.to_bytes(8, "little"),
                            is_extended_id=False))
        sent += 1
    # THEN every frame is there, in order, and the kernel dropped none (tolerance: exact)
    got = _drain(rx)
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(n))
    st = rx.stats()
    assert st["kernel_drops"] == 0 and st["frames_received"] == n
    assert st["rcvbuf_bytes"] >= st["rcvbuf_wanted_bytes"], st


def test_undersized_buffer_losses_are_counted_exactly():
    # GIVEN a receive buffer of 64 KiB (about 85 frames), WHEN 2000 frames are sent unread
    tx = open_can_bus("socketcan", CHANNEL, receive=False)
    rx = open_can_bus("socketcan", CHANNEL, rcvbuf_bytes=64 << 10)
    try:
        n = 2000
        for i in range(n):
            tx.send(can.Message(arbitration_id=0x7A1, data=i.to_bytes(8, "little"),
                                is_extended_id=False))
        got = _drain(rx)
        # one more frame after the drain carries the drop count (SO_RXQ_OVFL)
        tx.send(can.Message(arbitration_id=0x7A1, data=b"\xff" * 8, is_extended_id=False))
        got += _drain(rx)
        st = rx.stats()
        # THEN received + dropped = sent, exactly, from both counters (SO_RXQ_OVFL, SO_MEMINFO)
        assert 0 < len(got) < n
        assert len(got) + st["kernel_drops"] == n + 1, st
    finally:
        rx.shutdown()
        tx.shutdown()


def test_frames_carry_the_imu_sample_time_as_on_the_loopback_transport(pair):
    tx, rx = pair
    frames = _imu_frames(20)
    for m in frames:
        tx.send(m)
    got = _drain(rx)
    # frame for frame: the same id, data and timestamp (float equality: the loopback carries the
    # IMU's float; SocketCAN's is rebuilt from the wire's whole microseconds)
    assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in got] == \
        [(m.arbitration_id, bytes(m.data), m.timestamp) for m in frames]
    # a corrupted IMU_TIME frame (CRC wrong) does not move the clock
    clock = SampleClock()
    clock.update(frames[0])
    bad = bytearray(frames[7].data)
    bad[3] ^= 0x01
    clock.update(can.Message(arbitration_id=wire.ID_TIME, data=bad, is_extended_id=False))
    assert clock.t_s == T0_S


def _ip(*args: str) -> None:
    subprocess.run([IP, "link", "set", CHANNEL, *args], check=True, timeout=10)


@pytest.mark.skipif(shutil.which("ip") is None, reason="needs iproute2's ip (and root)")
def test_link_down_up_one_counted_error_no_busy_loop_then_frames_again(pair):
    tx, rx = pair
    calls = {"n": 0, "none": 0, "frames": 0}
    stop = threading.Event()
    inner = rx._recv_internal

    def counting(timeout):
        calls["n"] += 1
        return inner(timeout)

    rx._recv_internal = counting  # type: ignore[method-assign]

    def reader():
        while not stop.is_set():
            m = rx.recv(0.1)  # the nav computer's reader loop; it must never raise
            calls["frames" if m is not None else "none"] += 1

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    try:
        time.sleep(0.3)
        _ip("down")
        time.sleep(0.2)
        with pytest.raises(can.CanOperationError):
            tx.send(can.Message(arbitration_id=0x7A2, data=b"down", is_extended_id=False))
        cpu0, wall0, n0 = time.process_time(), time.monotonic(), calls["n"]
        time.sleep(1.0)
        cpu_s, wall_s = time.process_time() - cpu0, time.monotonic() - wall0
        n_down = calls["n"] - n0
        _ip("up")
        time.sleep(0.2)
        for i in range(10):
            tx.send(can.Message(arbitration_id=0x7A2, data=bytes([i]) * 8, is_extended_id=False))
        time.sleep(0.5)
    finally:
        stop.set()
        th.join(2.0)
        subprocess.run([IP, "link", "set", CHANNEL, "up"], check=False, timeout=10)
    st = rx.stats()
    # THEN: one ENETDOWN, counted once as a link-down event; while down the reader polls at its
    # 0.1 s timeout (<= 20 receive calls in 1 s, < 0.2 s CPU: no busy loop); then frames flow
    assert st["errors"].get("ENETDOWN") == 1 and st["link_down_events"] >= 1, st
    assert n_down <= 20 and cpu_s < 0.2, (n_down, cpu_s, wall_s)
    assert calls["frames"] == 10
    assert tx.stats()["errors"].get("tx_ENETDOWN") == 1


def test_foreign_node_and_error_frames_are_ignored_and_counted(pair):
    tx, rx = pair
    frames = _imu_frames(50)
    other = [can.Message(arbitration_id=0x7A3, data=bytes(8), is_extended_id=False),
             can.Message(arbitration_id=0x18FF1234, data=b"\x01\x02", is_extended_id=True)]
    errs = [make_error_frame("bus_off"), make_error_frame("restarted"),
            make_error_frame(controller=("rx_passive", "tx_warning"))]
    # interleave: foreign frames between samples, error frames at samples 10, 20, 30
    for k in range(50):
        for m in frames[7 * k: 7 * k + 7]:
            tx.send(m)
        for m in other:
            tx.send(m)
        if k in (10, 20, 30):
            tx.send(errs[k // 10 - 1])
    drv = CanImuDriver(200.0)
    samples = [s for m in _drain(rx) if (s := drv.feed(m)) is not None]
    rep = drv.report()
    # THEN every IMU sample decoded, nothing lost; 100 foreign frames and 3 error frames counted
    assert len(samples) == 50 and rep["lost_samples"] == 0
    assert rep["foreign_frames"] == 100
    assert rep["rejected_by_reason"] == {"unknown_id": 100}
    assert rep["frames_received"] == 50 * 7 + 100 + 3
    assert rep["error_frames_by_class"] == {"bus_off": 1, "controller": 1,
                                            "controller_rx_passive": 1,
                                            "controller_tx_warning": 1, "restarted": 1}
    assert rep["bus_off_events"] == 1 and rep["bus_off"] is False


@pytest.mark.skipif(shutil.which("cangen") is None, reason="needs can-utils' cangen")
def test_cangen_on_the_bus_is_ignored_by_id_and_counted(pair):
    # GIVEN a second node (can-utils' cangen: 300 frames of id 0x7A4, 8 bytes, every 1 ms)
    tx, rx = pair
    gen = subprocess.Popen([CANGEN, CHANNEL, "-I", "7A4", "-L", "8", "-D", "i", "-g", "1",
                            "-n", "300"])
    frames = _imu_frames(100)
    for k in range(100):  # WHEN the IMU sends 100 samples meanwhile
        for m in frames[7 * k: 7 * k + 7]:
            tx.send(m)
        time.sleep(0.002)
    assert gen.wait(20) == 0
    drv = CanImuDriver(200.0)
    samples = [s for m in _drain(rx) if (s := drv.feed(m)) is not None]
    # THEN all 100 samples decode, and the 300 foreign frames are counted (exact)
    assert len(samples) == 100 and drv.report()["foreign_frames"] == 300
    assert rx.stats()["kernel_drops"] == 0
