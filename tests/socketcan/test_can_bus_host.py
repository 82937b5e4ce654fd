"""The bus layer's pieces that need no SocketCAN (they run in the quick tier everywhere): the bench
clock rebuilt from IMU_TIME frames, error-frame classes, the receive-buffer size, the loopback
transport's send-only mode and counters, and the IMU driver's handling of error frames."""

from __future__ import annotations

import socket

import can
import pytest

from archytas.app.launcher import free_port
from archytas.bus.can_bus import (
    FRAME_TRUESIZE_BYTES,
    SampleClock,
    error_frame_classes,
    make_error_frame,
    open_can_bus,
    rcvbuf_bytes_for,
)
from archytas.contracts import imu_can as wire
from nav_computer.drivers.can_imu import CanImuDriver


def _sample_frames(t_s: float, k: int) -> list[can.Message]:
    s = wire.ImuWireSample(sample_time_s=t_s, accel_body_mps2=(0.0, 0.0, -9.8),
                           gyro_body_radps=(0.0, 0.0, 0.0), incl_roll_rad=0.0,
                           incl_pitch_rad=0.0, heading_rad=0.5)
    return wire.ImuFrameEncoder().encode(s, k % wire.COUNTER_MODULUS)


def test_sample_clock_rebuilds_the_imus_float_exactly():
    # the 1994 half-doublet's start and a 2024 time, 400 samples at 200 Hz and at 400 Hz
    # (reference: the IMU stamps k / rate_hz; tolerance: float equality)
    clock = SampleClock()
    for t0, rate in ((455_709_609.0, 200.0), (1_404_000_000.0, 400.0)):
        k0 = round(t0 * rate)
        for k in range(k0, k0 + 400):
            frames = _sample_frames(k / rate, k)
            assert clock.update(frames[0]) == frames[0].timestamp == k / rate
            for m in frames[1:]:  # the other six frames leave the clock where it is
                assert clock.update(m) == k / rate


def test_sample_clock_ignores_what_is_not_a_valid_imu_time_frame():
    clock = SampleClock()
    assert clock.update(can.Message(arbitration_id=0x7A0, data=bytes(8))) is None
    good = _sample_frames(455_709_609.0, 0)[0]
    bad = bytearray(good.data)
    bad[5] ^= 0x10
    assert clock.update(can.Message(arbitration_id=wire.ID_TIME, data=bad)) is None
    ext = can.Message(arbitration_id=wire.ID_TIME, data=good.data, is_extended_id=True)
    assert clock.update(ext) is None
    assert clock.update(good) == 455_709_609.0


def test_error_frame_classes_round_trip_and_bad_names_refused():
    m = make_error_frame("bus_off", "restarted", controller=("tx_passive",))
    assert m.is_error_frame and m.arbitration_id == 0x040 | 0x100 | 0x004 and m.data[1] == 0x20
    assert error_frame_classes(m) == ["controller", "bus_off", "restarted",
                                      "controller_tx_passive"]
    assert error_frame_classes(can.Message(arbitration_id=0x40)) == []  # not an error frame
    with pytest.raises(ValueError, match="allowed"):
        make_error_frame(controller=("passive",))


def test_receive_buffer_holds_the_lockstep_worst_case_at_400_hz():
    # 4 x (window 0.5 s + 2 acks of 0.05 s) = 2.4 s of 7 frames at 400 Hz = 6720 frames
    assert rcvbuf_bytes_for() == 6720 * FRAME_TRUESIZE_BYTES
    assert rcvbuf_bytes_for(200.0, 1.0) == 1400 * FRAME_TRUESIZE_BYTES
    with pytest.raises(ValueError, match="positive"):
        rcvbuf_bytes_for(0.0)


def test_loopback_send_only_bus_has_no_receiving_socket_and_counts():
    ch = f"239.74.67.9:{free_port(socket.SOCK_DGRAM)}"
    tx = open_can_bus("archytas_loopback", ch, receive=False)
    rx = open_can_bus("archytas_loopback", ch)
    try:
        with pytest.raises(NotImplementedError):
            tx.fileno()
        assert tx.recv(0.05) is None
        for i in range(100):
            tx.send(can.Message(arbitration_id=0x100, data=bytes([i]) * 8, is_extended_id=False))
        got = [rx.recv(1.0) for _ in range(100)]
        assert all(m is not None for m in got)
        st = rx.stats()
        assert st["frames_received"] == 100 and st["kernel_drops"] == 0, st
        assert tx.stats()["receive"] is False and tx.stats()["kernel_drops"] is None
    finally:
        tx.shutdown()
        rx.shutdown()


def test_driver_keeps_error_frames_out_of_the_decoder():
    drv = CanImuDriver(200.0)
    frames = _sample_frames(455_709_609.0, 0)
    out = [drv.feed(m) for m in frames[:3]]
    out.append(drv.feed(make_error_frame("bus_off")))
    out += [drv.feed(m) for m in frames[3:]]
    # the sample completes although a bus-off report came between its frames
    assert sum(s is not None for s in out) == 1
    rep = drv.report({"kernel_drops": 0})
    assert rep["error_frames_by_class"] == {"bus_off": 1} and rep["rejected_by_reason"] == {}
    assert rep["bus_off_events"] == 1 and rep["bus_off"] is False  # cleared by the sample
    assert rep["bus"] == {"kernel_drops": 0}
