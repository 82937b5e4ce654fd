"""The reference station's RTCM 3 forwarded on MAVLink as GPS_RTCM_DATA (id 233), as autopilots
take corrections.  References: MAVLink common.xml GPS_RTCM_DATA (180 data bytes; flags bit 0
fragmented, bits 1-2 fragment id, bits 3-7 sequence id; "fully reconstructed when either all 4
fragments are present, or all the fragments before the first fragment with a non full payload
is received"), implemented independently below as the autopilot's reassembler; pyrtcm (a kept
RTCM 3 parser) for the frames put back together; RTCM 10403.3 (frames up to 1029 bytes)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pyrtcm import RTCMReader

from nav_computer.core import NavComputer
from nav_computer.mavlink.rtcm_inject import RtcmTooLong, fragments
from nav_computer.output import TangentPlane
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario
from tests.helpers.net import free_udp_port


class Reassembler:
    """An autopilot's side of GPS_RTCM_DATA, from the common.xml text alone."""

    def __init__(self) -> None:
        self.out: list[bytes] = []
        self._seq: int | None = None
        self._parts: dict[int, bytes] = {}

    def add(self, flags: int, n: int, data: bytes) -> None:
        if not flags & 1:
            self.out.append(bytes(data[:n]))
            self._seq, self._parts = None, {}
            return
        fid, seq = (flags >> 1) & 3, flags >> 3
        if seq != self._seq:
            self._seq, self._parts = seq, {}
        self._parts[fid] = bytes(data[:n])
        ids = sorted(self._parts)
        if ids != list(range(len(ids))):
            return
        short = [i for i in ids if len(self._parts[i]) < 180]
        if len(ids) == 4 or short:
            last = 3 if not short else short[0]
            self.out.append(b"".join(self._parts[i] for i in range(last + 1)))
            self._seq, self._parts = None, {}


@pytest.mark.parametrize("n", [1, 100, 179, 180, 181, 359, 360, 361, 539, 540, 541, 719, 720])
def test_fragments_reassemble_by_the_spec_rule(n):
    # GIVEN a frame of n bytes (every boundary of the 180-byte fragments)
    frame = bytes((7 * k + 3) % 256 for k in range(n))
    parts = fragments(frame, sequence=37)
    # THEN each part is 180 data bytes, one sequence id (37 mod 32 = 5) on fragmented ones,
    # fragment ids 0, 1, ..., and the spec's reassembler gives the frame back exactly once
    r = Reassembler()
    for flags, ln, data in parts:
        assert len(data) == 180 and 0 <= ln <= 180
        r.add(flags, ln, data)
    assert r.out == [frame]
    if n <= 180:
        assert len(parts) == 1 and parts[0][0] & 1 == 0
    else:
        assert {f >> 3 for f, _, _ in parts} == {5}
        assert [(f >> 1) & 3 for f, _, _ in parts] == list(range(len(parts)))
        # a multiple of 180 below 720 ends with an empty fragment, else the autopilot waits
        assert len(parts) == (n + 179) // 180 + (1 if n % 180 == 0 and n < 720 else 0)


def test_a_frame_longer_than_four_fragments_is_refused():
    with pytest.raises(RtcmTooLong, match="721 bytes"):
        fragments(bytes(721), 0)


def _run(tmp_path, forward: bool):
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    sc = scenario()
    sim = WireSim(sc)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    nc = NavComputer(sc, "fake", tmp_path, estimator=fe,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{port}"])
    if forward:
        nc.params.set("NAV_RTCM_FWD", 1.0)
    ev = sim.wires(3.0)
    got = []
    for i in range(0, len(ev), 300):
        feed(nc, ev[i:i + 300])
        while (m := gcs.recv_match(type="GPS_RTCM_DATA", blocking=False)) is not None:
            got.append(m)
    nc.finish()
    while (m := gcs.recv_match(type="GPS_RTCM_DATA", blocking=True, timeout=0.3)) is not None:
        got.append(m)
    sent = [p for _, w, p in ev if w == "rtcm"]
    counts = dict(nc.mav.counts)
    nc.close()
    gcs.close()
    return got, sent, counts


def test_rtcm_forwarded_byte_identical_when_enabled(tmp_path):
    # GIVEN 3 s of wires (the station's 1005, the 1019 ephemerides, a 1004 a second) and
    # NAV_RTCM_FWD = 1
    got, sent, counts = _run(tmp_path, forward=True)
    # THEN the autopilot's reassembler gets every RTCM frame back, byte for byte, in order, and
    # pyrtcm parses each
    r = Reassembler()
    for m in got:
        r.add(m.flags, m.len, bytes(m.data))
    frames = [f for chunk in sent for f in _split_frames(chunk)]
    assert r.out == frames and len(frames) >= 5
    ids = [RTCMReader.parse(f).identity for f in r.out]
    assert "1004" in ids and "1019" in ids and "1005" in ids
    assert counts["GPS_RTCM_DATA"] == len(got)


def test_nothing_forwarded_by_default(tmp_path):
    got, sent, counts = _run(tmp_path, forward=False)
    assert sent and not got and "GPS_RTCM_DATA" not in counts


def _split_frames(chunk: bytes) -> list[bytes]:
    """RTCM 3 frames of a chunk by their length field (RTCM 10403.3 table 4-1: preamble 0xD3,
    6 reserved bits, 10-bit length, payload, 24-bit CRC)."""
    out, k = [], 0
    while k < len(chunk):
        assert chunk[k] == 0xD3
        n = ((chunk[k + 1] & 0x03) << 8) | chunk[k + 2]
        out.append(chunk[k:k + n + 6])
        k += n + 6
    return out
