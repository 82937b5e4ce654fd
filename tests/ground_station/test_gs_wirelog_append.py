"""A restarted recorder or ground station appends to its wire logs and tlog: nothing an earlier
process recorded is lost.  A torn final record (a process killed mid-flush) is moved aside, bytes
unchanged, so the log stays readable by the strict readers.

References: the framing of each log (wirelog module doc: uint32 LE length prefix; UBX length at
bytes 4-5 + 8 and Fletcher-8, u-blox spec 3.4; RTCM 10-bit length + 6 and CRC-24Q, RTCM 10403;
candump -L one frame per line), and pymavlink's own tlog reader."""

from __future__ import annotations

import os
import time

import can
import pytest
from pyrtcm.rtcmhelpers import calc_crc24q
from pyubx2 import calc_checksum

from archytas import wirelog as wl
from archytas.contracts.truth import encode_truth

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from ground_station.monitor import TlogWriter


def ubx(cls_id: bytes, payload: bytes) -> bytes:
    body = cls_id + len(payload).to_bytes(2, "little") + payload
    return b"\xb5\x62" + body + calc_checksum(body)


def rtcm(payload: bytes) -> bytes:
    head = bytes([0xD3, (len(payload) >> 8) & 0x03, len(payload) & 0xFF]) + payload
    return head + calc_crc24q(head).to_bytes(3, "big")


def test_truth_bin_appends_and_moves_a_torn_record_aside(tmp_path, truth_sample):
    p = tmp_path / wl.TRUTH_BIN
    first = [encode_truth(truth_sample(k)) for k in range(3)]
    with wl.TruthBinWriter(p) as w:
        for x in first:
            w.write(x)
    # GIVEN a process killed mid-flush: half of a fourth record at the end
    torn = (len(first[0])).to_bytes(4, "little") + first[0][:37]
    with open(p, "ab") as f:
        f.write(torn)
    # WHEN the restarted recorder opens the log and records two more samples
    more = [encode_truth(truth_sample(k)) for k in (3, 4)]
    w = wl.TruthBinWriter(p)
    for x in more:
        w.write(x)
    w.close()
    # THEN all five are there in order, the torn bytes sit unchanged beside the log
    assert list(wl.iter_truth_bin(p)) == first + more
    assert w.torn_tail_bytes == len(torn)
    assert (tmp_path / f"{wl.TRUTH_BIN}.torn-1").read_bytes() == torn
    assert w.samples == 2


def test_ubx_log_appends_keeps_garbage_and_cuts_only_a_torn_final_frame(tmp_path):
    p = tmp_path / wl.ROVER_UBX
    a, b, c = ubx(b"\x01\x07", bytes(92)), ubx(b"\x02\x15", bytes(range(40))), ubx(b"\x01\x22",
                                                                                    bytes(20))
    # a garbage fault's bytes, with a sync and an absurd declared length, then a good frame
    garbage = b"\xb5\x62\x01\x07\xff\xff" + b"\x00" * 5
    with wl.FrameLogWriter(p) as w:
        w.write(a)
        w.write(garbage)
        w.write(b)
    with open(p, "ab") as f:
        f.write(c[:11])  # torn: the frame's declared length runs past the end
    with wl.FrameLogWriter(p) as w:
        w.write(c)
    assert w.torn_tail_bytes == 11
    assert p.read_bytes() == a + garbage + b + c
    st = wl.ReadStats()
    assert list(wl.iter_ubx_frames(p, errors="skip", stats=st)) == [a, b, c]
    assert (tmp_path / f"{wl.ROVER_UBX}.torn-1").read_bytes() == c[:11]


@pytest.mark.parametrize("cut", [1, 2, 5])
def test_rtcm_log_appends_after_a_torn_header_or_body(tmp_path, cut):
    p = tmp_path / wl.BASE_RTCM3
    f1, f2 = rtcm(bytes(range(19))), rtcm(bytes(30))
    with wl.FrameLogWriter(p) as w:
        w.write(f1)
    with open(p, "ab") as f:
        f.write(f2[:cut])
    with wl.FrameLogWriter(p) as w:
        w.write(f2)
    assert list(wl.iter_rtcm_frames(p)) == [f1, f2]
    assert w.torn_tail_bytes == cut


def test_can_log_appends_and_moves_a_line_without_newline_aside(tmp_path):
    p = tmp_path / wl.CAN_LOG
    t0 = 2400 * 604800 + 72000.0
    msgs = [can.Message(timestamp=t0 + 0.005 * k, arbitration_id=0x170 + k % 7,
                        is_extended_id=False, data=bytes([k] * 8)) for k in range(6)]
    with wl.CanLogWriter(p) as w:
        for m in msgs[:3]:
            w.write(m)
    with open(p, "ab") as f:
        f.write(b"(1451606400.005000) can0 17")  # torn line
    with wl.CanLogWriter(p) as w:
        for m in msgs[3:]:
            w.write(m)
        n_bytes = w.bytes
    got = list(wl.iter_can_log(p))
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in msgs]
    assert w.torn_tail_bytes == len(b"(1451606400.005000) can0 17")
    assert 0 < n_bytes < p.stat().st_size  # the second writer counts only what it added


def test_tlog_appends_across_a_restart(tmp_path):
    p = tmp_path / "telemetry.tlog"
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    now = time.time()
    for run in range(2):  # the ground station, then the same after a restart
        w = TlogWriter(p)
        for k in range(3):
            w.write(mav.MAVLink_heartbeat_message(1, 3, 0, 10 * run + k, 4, 3).pack(enc),
                    now + k)
        w.close()
    rd = mavutil.mavlink_connection(str(p))
    got = []
    while (m := rd.recv_match()) is not None:
        got.append(m.custom_mode)
    assert got == [0, 1, 2, 10, 11, 12]
