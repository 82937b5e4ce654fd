"""The IMU driver with the shared codec's compiled decode (its default) against the driver with
cantools' reference decode (``fast_decode=False``), on a stream holding every reject reason of
archytas/contracts/imu_can/assembler.py: the same samples bit for bit, the same counts."""

from __future__ import annotations

import can
import numpy as np

from archytas.contracts import imu_can
from nav_computer.drivers.can_imu import CanImuDriver
from tests.helpers.nav_wiresim import WireSim, scenario


def _stream(sim, rng) -> list[can.Message]:
    """Good samples with broken frames mixed in: CRC, DLC, unknown id, remote, duplicate,
    out of order, incomplete samples and lost samples (counter jumps)."""
    out: list[can.Message] = []
    t = sim.t0
    for k in range(300):
        frames = sim.imu_frames(t + k * 0.005)
        r = rng.integers(0, 12)
        if r == 0:
            d = bytearray(frames[3].data)
            d[4] ^= 0x01
            frames[3] = can.Message(
                timestamp=frames[3].timestamp,
                arbitration_id=frames[3].arbitration_id,
                is_extended_id=False,
                dlc=8,
                data=d,
            )
        elif r == 1:
            frames.insert(2, can.Message(arbitration_id=imu_can.ID_RATE_XY, is_extended_id=False,
                                         dlc=3, data=b"\x00\x01\x02"))
        elif r == 2:
            frames.insert(4, can.Message(arbitration_id=0x555, is_extended_id=False, dlc=8,
                                         data=bytes(8)))
        elif r == 3:
            frames.insert(1, can.Message(arbitration_id=imu_can.ID_TIME, is_extended_id=False,
                                         is_remote_frame=True))
        elif r == 4:
            frames.insert(5, frames[5])  # duplicate
        elif r == 5:
            frames = frames[:4]  # incomplete: the next sample begins
        elif r == 6:
            continue  # a whole sample lost
        elif r == 7 and out:
            frames = frames + [out[-3]]  # a frame of an older sample
        out.extend(frames)
    return out


def test_driver_with_fast_decode_equals_cantools_decode():
    # GIVEN the same broken stream fed to a driver with cantools' decode and one with the fast one
    sim = WireSim(scenario())
    stream = _stream(sim, np.random.default_rng(7))
    ref, fast = CanImuDriver(200.0, fast_decode=False), CanImuDriver(200.0)
    a = [ref.feed(m) for m in stream]
    b = [fast.feed(m) for m in stream]
    # THEN the same samples come out, bit for bit, and the same frames are rejected by reason
    assert [x is None for x in a] == [x is None for x in b]
    sa = [x for x in a if x is not None]
    sb = [x for x in b if x is not None]
    assert len(sa) > 150
    for x, y in zip(sa, sb, strict=False):
        assert (x.t_s, x.dt_s, x.incl_roll_rad, x.incl_pitch_rad, x.heading_rad, x.status_ok) == (
            y.t_s, y.dt_s, y.incl_roll_rad, y.incl_pitch_rad, y.heading_rad, y.status_ok)
        assert np.array_equal(x.accel_body_mps2, y.accel_body_mps2)
        assert np.array_equal(x.gyro_body_radps, y.gyro_body_radps)
    assert ref.last_wire == fast.last_wire
    assert ref.report() == fast.report()
    assert set(ref.rejected) >= {"bad_crc", "wrong_dlc", "unknown_id", "bad_frame", "duplicate",
                                 "incomplete", "counter_jump"}
