"""The IMU-on-CAN wire contract (archytas/contracts/imu_can.{dbc,py}): golden frames, DBC
round trip, CRC, range refusal, and the decoder's reject policy."""

from __future__ import annotations

import itertools
import math
import random
from collections import Counter

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archytas.contracts import imu_can as w
from tests.helpers.golden import GOLDEN_COUNTER, GOLDEN_FRAMES, GOLDEN_SAMPLE


def crc8_j1850_bitwise(data: bytes) -> int:
    """SAE J1850 CRC-8 bit by bit (poly 0x1D, init 0xFF, xor-out 0xFF), independent of the table."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_j1850_check_value():
    # The CRC catalogue / AUTOSAR SWS CRC Library: CRC-8 SAE J1850 of "123456789" is 0x4B.
    assert w.crc8_j1850(b"123456789") == 0x4B
    assert crc8_j1850_bitwise(b"123456789") == 0x4B
    rnd = random.Random(7)
    for _ in range(200):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 12)))
        assert w.crc8_j1850(data) == crc8_j1850_bitwise(data)


def test_golden_frames_encode_exactly():
    msgs = w.encode_sample(GOLDEN_SAMPLE, GOLDEN_COUNTER)
    assert [m.arbitration_id for m in msgs] == list(w.FRAME_IDS)
    for m in msgs:
        assert not m.is_extended_id and m.dlc == 8
        assert m.timestamp == GOLDEN_SAMPLE.sample_time_s  # frame timestamp = sample time
        assert bytes(m.data) == GOLDEN_FRAMES[m.arbitration_id], hex(m.arbitration_id)


def test_golden_frames_layout_by_hand():
    """Raw values computed by hand from the DBC scales, compared with the bytes (little-endian)."""
    f = GOLDEN_FRAMES

    def s24(b: bytes) -> int:
        return int.from_bytes(b, "little", signed=True)

    for fid, data in f.items():
        assert data[0] == crc8_j1850_bitwise(bytes([fid & 0xFF, fid >> 8]) + data[1:])
        assert data[1] & 0x0F == GOLDEN_COUNTER
    tm = int.from_bytes(f[0x170], "little")
    assert (tm >> 12) & 0xFFF == 753  # GPS week
    assert tm >> 24 == 295209005000  # time of week in us
    assert s24(f[0x171][2:5]) == round(0.16810 / 2e-5)
    assert s24(f[0x171][5:8]) == round(0.02500 / 2e-5)
    assert s24(f[0x172][2:5]) == 12345  # 1 urad/s
    assert s24(f[0x172][5:8]) == -100000
    assert s24(f[0x173][2:5]) == round(-9.799 / 2e-5)
    assert s24(f[0x173][5:8]) == 42100
    assert s24(f[0x174][2:5]) == -3100 and s24(f[0x174][5:8]) == 17200
    assert int.from_bytes(f[0x175][2:5], "little") == 1570796
    assert int.from_bytes(f[0x175][5:7], "little") == 87 and f[0x175][7] & 1 == 1
    st_ = f[0x176]
    assert st_[1] >> 4 == 0  # grade code thesis-1994
    assert int.from_bytes(st_[2:4], "little", signed=True) == 2537  # 0.01 degC
    assert st_[4] == 0b0001_0111  # accel/gyro/incl valid, gyro saturated
    assert int.from_bytes(st_[5:7], "little") & 0x1FF == 200


def test_cantools_decodes_golden_frames():
    db = w.load_db()
    dec = {fid: db.decode_message(fid, data) for fid, data in GOLDEN_FRAMES.items()}
    assert dec[0x170]["GPS_WEEK"] == 753
    assert dec[0x170]["GPS_TOW"] == pytest.approx(295209.005, abs=1e-7)
    assert dec[0x171]["ACCEL_X"] == pytest.approx(0.1681, abs=1e-5)
    assert dec[0x172]["RATE_Y"] == pytest.approx(-0.1, abs=5e-7)
    assert dec[0x173]["ACCEL_Z"] == pytest.approx(-9.799, abs=1e-5)
    assert dec[0x173]["RATE_Z"] == pytest.approx(0.0421, abs=5e-7)
    assert dec[0x174]["INCL_ROLL"] == pytest.approx(-0.0031, abs=5e-7)
    assert dec[0x175]["HEADING"] == pytest.approx(1.570796, abs=5e-7)
    assert dec[0x175]["HEADING_VALID"] == "valid"
    assert dec[0x176]["IMU_GRADE"] == "thesis-1994"
    assert dec[0x176]["TEMPERATURE"] == pytest.approx(25.37, abs=1e-9)
    assert dec[0x176]["GYRO_SATURATED"] == 1 and dec[0x176]["SAMPLE_RATE"] == 200
    # and the contract decoder rebuilds the sample (within the wire LSBs)
    d = w.ImuCanDecoder()
    out = [d.feed(can.Message(arbitration_id=i, data=b, is_extended_id=False)) for i, b in
           GOLDEN_FRAMES.items()]
    s = out[-1]
    assert out[:-1] == [None] * 6 and s is not None
    assert s.sample_time_s == pytest.approx(GOLDEN_SAMPLE.sample_time_s, abs=1e-6)
    for a, b in zip(s.accel_body_mps2, GOLDEN_SAMPLE.accel_body_mps2, strict=False):
        assert a == pytest.approx(b, abs=w.ACCEL_LSB_MPS2 / 2)
    for a, b in zip(s.gyro_body_radps, GOLDEN_SAMPLE.gyro_body_radps, strict=False):
        assert a == pytest.approx(b, abs=w.RATE_LSB_RADPS / 2)
    assert s.gyro_saturated and not s.accel_saturated and not s.status_ok
    assert s.grade == "thesis-1994" and s.counter == GOLDEN_COUNTER and s.rate_hz == 200
    assert d.accepted == 7 and sum(d.rejected.values()) == 0


def _signal_tuple(sg):
    return (sg.name, sg.start, sg.length, sg.byte_order, sg.is_signed, sg.scale, sg.offset,
            sg.minimum, sg.maximum, sg.unit, sg.comment,
            dict(sg.choices) if sg.choices else None)


def test_dbc_dump_reload_has_no_differences(tmp_path):
    db = w.load_db()
    out = tmp_path / "dumped.dbc"
    cantools.database.dump_file(db, str(out))
    db2 = cantools.database.load_file(str(out), strict=True)
    assert [m.frame_id for m in db.messages] == [m.frame_id for m in db2.messages]
    for m1 in db.messages:
        m2 = db2.get_message_by_frame_id(m1.frame_id)
        assert (
            m1.name,
            m1.length,
            m1.is_extended_frame,
            m1.cycle_time,
            m1.comment,
            m1.senders,
        ) == (m2.name, m2.length, m2.is_extended_frame, m2.cycle_time, m2.comment, m2.senders)
        assert [_signal_tuple(s) for s in m1.signals] == [_signal_tuple(s) for s in m2.signals]
    assert db.dbc.attributes["Baudrate"].value == db2.dbc.attributes["Baudrate"].value == 1000000
    # dumping the reloaded database again gives the same text (a fixed point)
    out2 = tmp_path / "dumped2.dbc"
    cantools.database.dump_file(db2, str(out2))
    assert out.read_text() == out2.read_text()


def test_dbc_shape_is_classic_can():
    db = w.load_db()
    assert sorted(m.frame_id for m in db.messages) == sorted(w.FRAME_IDS)
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame and m.frame_id < 0x800
        names = [s.name for s in m.signals]
        crc = [s for s in m.signals if s.name.endswith("_CRC")]
        ctr = [s for s in m.signals if s.name.endswith("_COUNTER")]
        assert len(crc) == 1 and (crc[0].start, crc[0].length) == (0, 8), names
        assert len(ctr) == 1 and (ctr[0].start, ctr[0].length) == (8, 4), names
        used = sum(s.length for s in m.signals)
        assert used <= 64


@pytest.mark.parametrize("field,value", [
    ("accel_body_mps2", (200.0, 0.0, 0.0)),
    ("gyro_body_radps", (0.0, -9.0, 0.0)),
    ("incl_pitch_rad", 1.6),
    ("heading_rad", 6.3),
    ("temperature_c", 400.0),
])
def test_out_of_range_is_refused_on_encode(field, value):
    import dataclasses

    bad = dataclasses.replace(GOLDEN_SAMPLE, **{field: value})
    with pytest.raises(cantools.database.EncodeError):
        w.encode_sample(bad, 0)


# ------------------------------------------------------------------------------- decoder

def _stream(n: int, t0: float = 455709609.0, rate: int = 200):
    out = []
    for k in range(n):
        s = w.ImuWireSample(sample_time_s=t0 + k / rate, accel_body_mps2=(0.1, 0.0, -9.8),
                            gyro_body_radps=(0.0, 0.01 * k, 0.0), incl_roll_rad=0.0,
                            incl_pitch_rad=0.01, heading_rad=1.0, rate_hz=rate)
        out.append(w.encode_sample(s, k))
    return out


def _feed_all(dec, msgs):
    return [s for s in (dec.feed(m) for m in msgs) if s is not None]


def _invariant(dec):
    rej = sum(v for k, v in dec.rejected.items() if k != "counter_jump")
    return dec.frames_fed == dec.accepted + dec.pending + rej


def test_clean_stream_all_accepted():
    dec = w.ImuCanDecoder()
    got = _feed_all(dec, [m for ms in _stream(40) for m in ms])
    assert len(got) == 40 and dec.accepted == 280 and not dec.rejected
    assert [s.counter for s in got] == [k % 16 for k in range(40)]
    assert all(b.sample_time_s > a.sample_time_s for a, b in itertools.pairwise(got))


def test_wrong_dlc_rejected_and_counted():
    dec = w.ImuCanDecoder()
    frames = _stream(3)
    m = frames[1][2]
    frames[1][2] = can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data)[:7],
                               is_extended_id=False)
    got = _feed_all(dec, [x for ms in frames for x in ms])
    assert dec.rejected["wrong_dlc"] == 1
    assert dec.rejected["incomplete"] == 6  # the other frames of sample 1
    assert len(got) == 2 and _invariant(dec)


def test_bad_crc_rejected_and_counted():
    dec = w.ImuCanDecoder()
    frames = _stream(3)
    m = frames[1][4]
    data = bytearray(m.data)
    data[5] ^= 0x10  # one bit flipped in the payload
    frames[1][4] = can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False)
    got = _feed_all(dec, [x for ms in frames for x in ms])
    assert dec.rejected["bad_crc"] == 1 and len(got) == 2 and _invariant(dec)


def test_identifier_is_protected_by_the_crc():
    """A frame whose identifier is corrupted into another IMU identifier fails the CRC."""
    dec = w.ImuCanDecoder()
    m = _stream(1)[0][1]  # ACCEL_XY
    dec.feed(can.Message(arbitration_id=w.ID_RATE_XY, data=m.data, is_extended_id=False))
    assert dec.rejected["bad_crc"] == 1


def test_counter_jump_detected_when_a_sample_is_lost():
    dec = w.ImuCanDecoder()
    frames = _stream(6)
    del frames[3]
    got = _feed_all(dec, [x for ms in frames for x in ms])
    assert dec.rejected["counter_jump"] == 1 and dec.lost_samples == 1
    assert len(got) == 5 and _invariant(dec)


def test_loss_of_a_whole_counter_cycle_detected_by_time():
    dec = w.ImuCanDecoder()
    frames = _stream(40)
    del frames[10:26]  # 16 samples: the counter wraps to the expected value
    got = _feed_all(dec, [x for ms in frames for x in ms])
    assert dec.rejected["counter_jump"] == 1 and dec.lost_samples == 16 and len(got) == 24


def test_a_sample_cut_by_an_outage_is_not_completed_16_samples_later():
    """GIVEN sample 10 cut after three frames (IMU_TIME among them: the link went down) and the
    link back 16 samples later (the 4-bit counter at the same value), WHEN sample 26 arrives
    whole, THEN its IMU_TIME starts its own sample (a later time with the same counter is not a
    duplicate) and no sample carries sample 10's time with sample 26's data.  Before the fix
    sample 26's frames 3-6 completed sample 10: a sample at 10's time, "IMU regained" at a time
    0.08 s older than the data (the vcan0 link-flap test, docs/socketcan.md)."""
    dec = w.ImuCanDecoder()
    frames = _stream(40)
    seq = [m for ms in frames[:10] for m in ms] + frames[10][:3] + \
        [m for ms in frames[26:] for m in ms]
    got = _feed_all(dec, seq)
    times = [round(s.sample_time_s - frames[0][0].timestamp, 3) for s in got]
    assert times == [k / 200 for k in range(10)] + [k / 200 for k in range(26, 40)]
    assert dec.rejected["incomplete"] == 3 and dec.lost_samples == 16 and _invariant(dec)


def test_drop_partial_keeps_a_cut_sample_from_being_completed_16_samples_later():
    """GIVEN sample 10 cut after three frames and the link back inside sample 26 (its IMU_TIME
    and two more frames refused: frames 3-6 alone, which carry no time), WHEN the wire is
    declared lost in between (``drop_partial``: the nav computer's "IMU lost"), THEN the cut
    sample is dropped (``incomplete``) and sample 26's frames cannot complete it; the stream
    resumes at sample 27.  Without it they do: a sample at 10's time with 26's data (reference:
    the same stream through a decoder that is not told)."""
    frames = _stream(40)
    t10 = frames[10][0].timestamp
    seq_before = [m for ms in frames[:10] for m in ms] + frames[10][:3]
    seq_after = frames[26][3:] + [m for ms in frames[27:] for m in ms]
    untold = w.ImuCanDecoder()
    chimera = _feed_all(untold, seq_before + seq_after)
    assert any(s.sample_time_s == t10 for s in chimera)  # the defect, when not told
    dec = w.ImuCanDecoder()
    got = _feed_all(dec, seq_before)
    assert dec.drop_partial() == 3
    got += _feed_all(dec, seq_after)
    assert [s.sample_time_s for s in got[10:]] == [ms[0].timestamp for ms in frames[27:]]
    # 3 frames of sample 10 (dropped) + 4 of sample 26 (no IMU_TIME: ended by sample 27)
    assert dec.rejected["incomplete"] == 3 + 4 and _invariant(dec)


def test_unknown_ids_and_bad_frames_rejected():
    dec = w.ImuCanDecoder()
    good = _stream(1)[0]
    dec.feed(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
    dec.feed(can.Message(arbitration_id=0x170, data=good[0].data, is_extended_id=True))
    dec.feed(can.Message(arbitration_id=0x171, is_remote_frame=True, dlc=8, is_extended_id=False))
    dec.feed(can.Message(arbitration_id=0x171, is_error_frame=True, is_extended_id=False))
    assert dec.rejected["unknown_id"] == 2 and dec.rejected["bad_frame"] == 2
    assert _feed_all(dec, good) and _invariant(dec)


def test_duplicates_reordering_and_stale_samples():
    dec = w.ImuCanDecoder()
    frames = _stream(5)
    seq = frames[0] + [frames[0][3]]  # duplicate of a completed sample's frame
    seq += frames[1][:3] + [frames[1][2]] + frames[1][3:]  # duplicate inside a sample
    seq += frames[3] + frames[2]  # sample 2 arrives after sample 3: counter behind
    got = _feed_all(dec, seq)
    assert [s.counter for s in got] == [0, 1, 3]
    assert dec.rejected["duplicate"] == 2
    assert dec.rejected["out_of_order"] == 7
    assert dec.rejected["counter_jump"] == 1 and _invariant(dec)


def test_sample_time_going_backwards_is_out_of_order():
    dec = w.ImuCanDecoder()
    a, b = _stream(2)
    older = w.encode_sample(w.ImuWireSample(455709608.0, (0, 0, -9.8), (0, 0, 0), 0, 0, 0), 2)
    got = _feed_all(dec, a + b + older)
    assert len(got) == 2 and dec.rejected["out_of_order"] == 7 and _invariant(dec)


def test_out_of_range_value_with_valid_crc_rejected():
    dec = w.ImuCanDecoder()
    data = bytearray(8)
    data[1] = 0x00
    data[2:5] = (6_500_000).to_bytes(3, "little")  # heading 6.5 rad > 2 pi
    data[0] = w.frame_crc(w.ID_HEADING, data)
    dec.feed(can.Message(arbitration_id=w.ID_HEADING, data=data, is_extended_id=False))
    assert dec.rejected["out_of_range"] == 1


@settings(max_examples=120, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8),
                          st.booleans()), max_size=60))
def test_decoder_never_raises_on_garbage(frames):
    dec = w.ImuCanDecoder()
    base = [m for ms in _stream(3) for m in ms]
    for i, (fid, data, ext) in enumerate(frames):
        dec.feed(can.Message(arbitration_id=fid, data=data, is_extended_id=ext))
        if i % 5 == 0 and base:
            dec.feed(base.pop(0))
    assert "decode_error" not in dec.rejected
    assert _invariant(dec)


def test_counts_reasons_in_a_counter():
    dec = w.ImuCanDecoder()
    assert isinstance(dec.rejected, Counter) and dec.accepted == 0 and dec.samples == 0


# ------------------------------------------------------------------------------- bus load

def test_frame_bits_within_iso_bounds_and_documented_load():
    """111 bits unstuffed (SOF..IFS) <= exact length <= 135 (worst-case stuffing, Davis et al.
    2007); the module doc's table: <= 18.9 % at 200 Hz and <= 37.8 % at 400 Hz."""
    msgs = [m for ms in _stream(50) for m in ms]
    bits = [w.can_frame_bits(m.arbitration_id, m.data) for m in msgs]
    assert min(bits) >= 111 and max(bits) <= w.WORST_CASE_FRAME_BITS
    # all-zero data stuffs one bit in every 5 of its 64 zeros (at least 12)
    assert w.can_frame_bits(0x170, bytes(8)) >= 111 + 12
    assert w.bus_load(200) == pytest.approx(200 * 7 * 135 / 1e6)
    assert w.bus_load(200) <= 0.189 + 1e-9 and w.bus_load(400) <= 0.378 + 1e-9
    mean = sum(bits) / len(bits)
    assert 0.15 < w.bus_load(200, mean) < 0.189


def test_split_gps_seconds_rounds_to_microseconds():
    wk, tow = w.split_gps_seconds(753 * 604800 + 604799.9999996)
    assert (wk, tow) == (754, 0)
    assert w.split_gps_seconds(1.0000004) == (0, 1_000_000)
    assert math.isclose(w.wrap_heading_rad(-0.1), 2 * math.pi - 0.1)


def _frame_bits_bitwise(arbitration_id: int, data: bytes) -> int:
    """Independent reference: the frame as a list of bits, CRC-15 bit by bit (ISO 11898-1,
    poly 0x4599), stuffing counted bit by bit (a stuff bit starts the next run)."""
    dlc = len(data)
    bits = [0] + [(arbitration_id >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0]
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1
    return len(bits) + stuffed + 13


def test_can_frame_bits_equals_bitwise_reference():
    rnd = random.Random(11)
    for _ in range(3000):
        fid = rnd.randrange(0x800)
        data = bytes(rnd.choice((0, 255, rnd.randrange(256))) for _ in range(rnd.randrange(9)))
        assert w.can_frame_bits(fid, data) == _frame_bits_bitwise(fid, data), (fid, data)
