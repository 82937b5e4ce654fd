"""The rover receiver's RXM-SFRBX (``emulators.gps_receiver.node.RoverUbxEncoder._subframes``):
the subframes of every tracked satellite on the IS-GPS-200 schedule, in the recorded stream of
``tests.helpers.gnss_frames.rover_frames`` (half-doublet, 80 s: from tow 295210, so frames
9840-9842 of the week, the last one page 18, whose subframe 4 ends 74 s in).

Where the reference values come from: pyubx2 (an independent UBX parser, checksum validated)
for the framing; IS-GPS-200 20.3.3.2 / 20.3.4.1 for the schedule (subframe k of a frame starts
at tow mod 30 = 6 (k - 1), the HOW carries the next subframe's TOW count) and Table 20-XIV
(``tests.helpers.lnav``) for every word's parity; the nav computer's own decoder and driver for
"accepted, ignored, not an error"; Debian's RTKLIB ``convbin`` (skipped when absent) against
the receiver's ``broadcast_ephemeris`` for the ephemerides.
"""

from __future__ import annotations

from collections import Counter

import pytest
from pyubx2 import VALCKSUM, UBXReader

from archytas.contracts import ubx as U
from tests.helpers.lnav import (
    RINEX,
    SF4P18,
    assert_rinex_matches,
    convbin_nav,
    decode,
    how,
    lsb_of,
    needs_convbin,
    ublox_word_parity_ok,
)


@pytest.fixture(scope="module")
def rover_stream():
    from tests.helpers.gnss_frames import rover_frames

    return rover_frames(80.0)


def test_pyubx2_parses_the_rovers_sfrbx_with_valid_checksums(rover_stream):
    sf = [f for f in rover_stream if f[2:4] == bytes(U.RXM_SFRBX)]
    assert len(sf) >= 24
    for f in sf:
        m = UBXReader.parse(f, validate=VALCKSUM)
        assert m.identity == "RXM-SFRBX" and (m.msg_cls, m.msg_id) == (b"\x02", b"\x13")
        assert m.numWords == 10 and m.version == 2 and m.gnssId == 0 and 1 <= m.svId <= 32
        words = [getattr(m, f"dwrd_{k:02d}") for k in range(1, 11)]
        assert ublox_word_parity_ok(words)


def test_rover_sends_each_subframe_at_the_epoch_it_completes(rover_stream):
    """One SFRBX per tracked satellite per completed subframe, after the RAWX of the epoch whose
    GPS time is the subframe's end; the HOW's TOW count x 6 s is that time (the next subframe's
    start); only subframes 1-3 and 4 page 18 are sent."""
    epoch_tow = None
    seen: Counter[tuple[int, int]] = Counter()
    tracked: dict[int, set[int]] = {}
    for f in rover_stream:
        m = UBXReader.parse(f)
        if m.identity == "RXM-RAWX":
            epoch_tow = round(m.rcvTow)
            tracked[epoch_tow] = {getattr(m, f"svId_{k:02d}") for k in range(1, m.numMeas + 1)}
        elif m.identity == "RXM-SFRBX":
            words = [getattr(m, f"dwrd_{k:02d}") for k in range(1, 11)]
            _, count, sf_id = how(words)
            assert epoch_tow is not None and count * 6 == epoch_tow
            assert sf_id == (epoch_tow - 6) % 30 // 6 + 1
            page = (epoch_tow - 6) // 30 % 25 + 1
            assert sf_id in (1, 2, 3) or (sf_id, page) == (4, 18)
            assert m.svId in tracked[epoch_tow]
            seen[(count, m.svId)] += 1
    assert set(seen.values()) == {1}
    counts = sorted({c for c, _ in seen})
    assert len(counts) >= 8 and any((c * 6 - 6) % 30 == 18 for c in counts)  # a subframe 4
    first_tow = min(tracked)
    for count, prn in seen:  # a satellite is heard for a whole subframe before it is sent
        assert all(prn in tracked[t] for t in range(count * 6 - 6, count * 6 + 1)
                   if t >= first_tow)
        assert count * 6 - 6 >= first_tow


def test_subframe_4_page_18_carries_the_receivers_aid_hui_ionosphere(rover_stream):
    """Reference: the AID-HUI of the same stream (float32 of the receiver's broadcast
    coefficients); the subframe quantizes them (Table 20-X), so within half an LSB."""
    hui = next(UBXReader.parse(f) for f in rover_stream if f[2:4] == bytes(U.AID_HUI))
    want = [hui.klobA0, hui.klobA1, hui.klobA2, hui.klobA3,
            hui.klobB0, hui.klobB1, hui.klobB2, hui.klobB3]
    sf4 = []
    for f in rover_stream:
        if f[2:4] == bytes(U.RXM_SFRBX):
            m = UBXReader.parse(f)
            words = [getattr(m, f"dwrd_{k:02d}") for k in range(1, 11)]
            if how(words)[2] == 4:
                sf4.append(decode(words, SF4P18))
    assert len(sf4) >= 6
    for got in sf4:
        assert got["sv_id"] == 56 and got["leap_s"] == hui.utcLS
        for name, v in zip(("a0", "a1", "a2", "a3", "b0", "b1", "b2", "b3"), want, strict=True):
            assert abs(got[name] - v) <= lsb_of(SF4P18, name) / 2 * (1 + 1e-6), name


def test_nav_computer_decoder_accepts_and_ignores_sfrbx(rover_stream):
    from nav_computer.drivers.ubx import UbxDriver

    dec = U.UbxDecoder()
    n_sf = sum(f[2:4] == bytes(U.RXM_SFRBX) for f in rover_stream)
    msgs = [dec.feed(f) for f in rover_stream]
    assert not dec.rejected and dec.accepted == len(rover_stream)
    assert dec.by_type["RXM-SFRBX"] == n_sf and msgs.count(None) == n_sf
    drv = UbxDriver(0.0)
    drv.feed(b"".join(rover_stream))
    r = drv.report()
    assert r["frames_rejected"] == 0 and r["frames_accepted"] == len(rover_stream)


@needs_convbin
def test_convbin_reads_the_receivers_ephemerides_from_a_recorded_stream(rover_stream, tmp_path):
    from archytas.gnss.receiver import Receiver
    from tests.helpers.gnss_frames import scenario

    header, recs = convbin_nav(tmp_path, b"".join(rover_stream))
    sf_prns = {UBXReader.parse(f).svId for f in rover_stream if f[2:4] == bytes(U.RXM_SFRBX)}
    assert len(recs) >= 6 and set(recs) <= sf_prns
    sc = scenario()
    rx = Receiver.from_scenario("rover", sc)
    t = sc.time.start_gps.seconds + 30.0  # the frame RTKLIB decoded (subframes 1-3 at 30-48 s)
    for prn, rec in recs.items():
        eph = rx.broadcast_ephemeris(prn, t)
        assert_rinex_matches(rec, eph, ("sqrt_a_sqrtm", "e", "i0_rad", "omega0_rad",
                                        "omega_rad", "m0_rad", "toe_s", "af0_s", "af1_sps",
                                        "tgd_s"))
        assert rec[RINEX.index("fit_h")] == 4.0 and eph.fit_interval_flag == 0
    # AND the header's Klobuchar coefficients are the page-18 ones: the AID-HUI's within half an
    # LSB of Table 20-X (or RINEX's 4 printed digits)
    hui = next(UBXReader.parse(f) for f in rover_stream if f[2:4] == bytes(U.AID_HUI))
    ion = {h[:4]: [float(h[5 + 12 * k:17 + 12 * k].replace("D", "E")) for k in range(4)]
           for h in header if "IONOSPHERIC CORR" in h}
    want = [hui.klobA0, hui.klobA1, hui.klobA2, hui.klobA3,
            hui.klobB0, hui.klobB1, hui.klobB2, hui.klobB3]
    names = ("a0", "a1", "a2", "a3", "b0", "b1", "b2", "b3")
    for got_v, v, name in zip(ion["GPSA"] + ion["GPSB"], want, names, strict=True):
        tol = max(lsb_of(SF4P18, name) / 2, 5e-4 * abs(v)) * (1 + 1e-6)
        assert abs(got_v - v) <= tol, (name, got_v, v)
