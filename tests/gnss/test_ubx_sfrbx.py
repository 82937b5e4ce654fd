"""The GPS LNAV encoder and RXM-SFRBX of the wire contract (``archytas.contracts.ubx``, GPS LNAV
section).

Where the reference values come from:

- parity: IS-GPS-200 Table 20-XIV's six equations evaluated bit by bit in
  ``tests.helpers.lnav`` (the encoder uses masks and popcounts); and a subframe recorded from a
  u-blox receiver (pyubx2's test suite, ``tests/test_stream.py`` parsing
  ``tests/pygpsdata-RXM.log``: RXM-SFRBX of GPS SV 5, subframe 4, GPS week 2128), whose parity
  those equations explain and whose 10 words the encoder reproduces from their data bits alone
  (parity, the t bits, the u-blox word form);
- field values: the decoder of ``tests.helpers.lnav``, from the bit numbers of IS-GPS-200
  Tables 20-I, 20-III and 20-V / Figure 20-1 and the scale factors of Tables 20-I, 20-III and
  20-IX / 20-X: every field within half an LSB of the values encoded;
- the real consumer: Debian's RTKLIB ``convbin`` on a stream built from the contract, every
  ephemeris field and the page-18 ionosphere / UTC parameters of its RINEX output within half an
  LSB (skipped when convbin is absent).
"""

from __future__ import annotations

import math
import random
from collections import Counter
from dataclasses import replace

import pytest

from archytas.contracts import ubx as U
from archytas.gnss.ephemeris import Ephemeris
from tests.helpers.lnav import (
    LSB,
    RINEX,
    SF1,
    SF2,
    SF3,
    SF4P18,
    assert_rinex_matches,
    bits_of,
    convbin_nav,
    decode,
    how,
    lsb_of,
    needs_convbin,
    parity_by_the_table,
    ublox_word_parity_ok,
)

# pyubx2 tests/test_stream.py: "<UBX(RXM-SFRBX, gnssId=GPS, svId=5, ... numWords=10, chn=0,
# version=2, ..., dwrd_01=583028782, ...)>" -- a u-blox receiver's output, week 2128
RECORDED_SV5 = [583028782, 2463198336, 394902765, 2566867280, 1062207503, 675481840,
                616371498, 2740700967, 768066377, 3045061856]


def test_recorded_ublox_subframe_obeys_table_20_xiv_in_the_ublox_form():
    # THEN the recorded words are a TLM (preamble 0x8B) and a HOW of subframe 4 ...
    assert (RECORDED_SV5[0] >> 22) & 0xFF == 0b10001011
    assert (RECORDED_SV5[1] >> 8) & 7 == 4
    # ... and the equations written here explain every parity bit of them
    assert ublox_word_parity_ok(RECORDED_SV5)


def test_encoder_reproduces_the_recorded_subframe_from_its_data_bits():
    data = [(w >> 6) & 0xFFFFFF for w in RECORDED_SV5]
    blanked = [d & ~0b11 if k in (1, 9) else d for k, d in enumerate(data)]  # t bits re-solved
    got = U.lnav_sfrbx_dwrds(blanked)
    assert got == [w & 0x3FFFFFFF for w in RECORDED_SV5]


def test_parity_matches_the_table_for_random_words():
    rng = random.Random(20)
    for _ in range(2000):
        d = rng.getrandbits(24)
        d29s, d30s = rng.getrandbits(1), rng.getrandbits(1)
        want = parity_by_the_table(bits_of(d, 24), d29s, d30s)
        assert bits_of(U.lnav_parity(d, d29s, d30s), 6) == want


def test_transmitted_words_carry_d30_inversion_and_zero_d29_d30_after_words_2_and_10():
    rng = random.Random(3)
    data = [rng.getrandbits(24) for _ in range(10)]
    w = U.lnav_transmitted_words(data)
    d30 = 0
    for k, x in enumerate(w):
        d = (x >> 6) & 0xFFFFFF
        src = d ^ (0xFFFFFF if d30 else 0)  # IS-GPS-200 20.3.5: D1..D24 = d XOR D30*
        if k not in (1, 9):
            assert src == data[k]
        else:  # only the t bits (23, 24) may differ, and they make D29 = D30 = 0
            assert src >> 2 == data[k] >> 2 and x & 0b11 == 0
        d30 = x & 1
    assert ublox_word_parity_ok(U.sfrbx_gps_dwrds(w))


EPH = Ephemeris(  # every field non-zero, both signs, near the ranges of real ephemerides
    prn=17, week=2300, toe_s=597_600.0, toc_s=597_600.0, sqrt_a_sqrtm=5153.795890808,
    e=0.0123456789, i0_rad=0.97123456789, omega0_rad=-2.81234567891,
    omega_rad=-1.75432109876, m0_rad=2.91234567890, delta_n_radps=4.51234e-9,
    idot_radps=-3.11234e-10, omega_dot_radps=-8.11234e-9, cuc_rad=-1.2345e-6,
    cus_rad=7.5123e-6, crc_m=250.54321, crs_m=-110.2468, cic_rad=1.1234e-7, cis_rad=-9.3456e-8,
    af0_s=-3.51234e-4, af1_sps=-9.1234e-12, af2_sps2=-8.3e-17, tgd_s=-1.1234e-8, iode=77,
    iodc=589, health=0, ura_index=3, fit_interval_flag=1, l2_code=1, l2p_flag=1)
HUI = U.IonoUtc(alpha=(1.1176e-8, 7.4506e-9, -5.9605e-8, -5.9605e-8),
                beta=(90112.0, -16384.0, -196608.0, -65536.0), leap_s=18,
                utc_a0_s=-9.31322575e-10, utc_a1_sps=-8.8817842e-16, utc_tow_s=405_504,
                utc_wnt=2300 % 256, utc_wnf=1929 % 256, utc_dn=7, utc_lsf=18)


def test_round_trip_recovers_every_ephemeris_field_within_half_an_lsb():
    tow_count = 99_601  # the subframe that ends at tow 597606 (a subframe 1 starts at 597600)
    sfs = {k: U.lnav_sfrbx_dwrds(U.lnav_subframe_data(k, tow_count + k - 1, 2300, EPH))
           for k in (1, 2, 3)}
    for k, d in sfs.items():
        assert how(d) == (0b10001011, tow_count + k - 1, k)
        assert ublox_word_parity_ok(d)
    got = {**decode(sfs[1], SF1), **decode(sfs[2], SF2), **decode(sfs[3], SF3)}
    assert got["week10"] == 2300 % 1024 and got["iode3"] == EPH.iode
    for table in (SF1, SF2, SF3):
        for name in table:
            if name in ("week10", "iode3"):
                continue
            want = getattr(EPH, name)
            assert abs(got[name] - want) <= lsb_of(table, name) / 2 * (1 + 1e-9), name


def test_round_trip_of_subframe_4_page_18():
    d = U.lnav_sfrbx_dwrds(U.lnav_subframe_data(4, 1000, 2300, iono_utc=HUI))
    assert how(d) == (0b10001011, 1000, 4) and ublox_word_parity_ok(d)
    got = decode(d, SF4P18)
    assert got["data_id"] == 1 and got["sv_id"] == 56  # Table 20-V: page 18 is SV ID 56
    want = dict(zip(("a0", "a1", "a2", "a3", "b0", "b1", "b2", "b3"), HUI.alpha + HUI.beta,
                    strict=True))
    want.update({k: getattr(HUI, k) for k in ("utc_a1_sps", "utc_a0_s", "utc_tow_s", "utc_wnt",
                                               "leap_s", "utc_wnf", "utc_dn", "utc_lsf")})
    for name, v in want.items():
        assert abs(got[name] - v) <= lsb_of(SF4P18, name) / 2 * (1 + 1e-9), name


def test_field_out_of_range_is_refused():
    with pytest.raises(ValueError, match="e"):
        U.lnav_subframe_data(2, 1, 2300, replace(EPH, e=0.6))  # 32 bits x 2^-33 < 0.5


def test_schedule_subframe_of_the_frame_page_and_next_tow():
    # tow 6 ends subframe 1 of frame 0 (page 1); the HOW says 1 (the next subframe starts at 6 s)
    assert U.lnav_schedule(6.0) == (1, 1, 1)
    assert U.lnav_schedule(30.0) == (5, 1, 5)
    assert U.lnav_schedule(17 * 30 + 24.0) == (4, 18, 89)
    week_end = 2300 * 604_800.0
    assert U.lnav_schedule(week_end) == (5, 20159 % 25 + 1, 0)  # last subframe of the week
    assert U.lnav_schedule(week_end + 6.0) == (1, 1, 1)  # pages restart at the week start
    with pytest.raises(ValueError):
        U.lnav_schedule(7.0)

def test_decoder_accepts_and_ignores_sfrbx_and_checks_its_length():
    good = U.encode_rxm_sfrbx(17, U.lnav_sfrbx_dwrds(U.lnav_subframe_data(2, 1, 2300, EPH)))
    dec = U.UbxDecoder()
    assert dec.feed(good) is None and dec.accepted == 1 and not dec.rejected
    assert dec.by_type == Counter({"RXM-SFRBX": 1}) and U.message_name(good) == "RXM-SFRBX"
    # a frame whose numWords disagrees with its length is rejected as bad_length
    bad = U.frame(*U.RXM_SFRBX, bytes([0, 5, 0, 0, 9, 0, 2, 0]) + bytes(40))
    assert dec.feed(bad) is None and dec.rejected == Counter({"bad_length": 1})
    broken = good[:-1] + bytes([good[-1] ^ 1])
    assert dec.feed(broken) is None and dec.rejected["bad_checksum"] == 1


@needs_convbin
def test_convbin_reads_every_field_and_the_ionosphere_of_page_18(tmp_path):
    """A stream built from the contract (one RAWX for the time, subframes 1-3 of EPH, subframe 4
    page 18 of HUI): RTKLIB's values of every ephemeris field and of the Klobuchar alpha/beta in
    the RINEX header within half an LSB."""
    tow0 = 597_600  # a frame start (the contract encodes page 18 whatever the frame; the
    # rover sends it in page-18 frames only, ``lnav_schedule``)
    meas = U.RawxMeasurement(0, EPH.prn, 2.1e7, 1.1e8, -100.0, 45, 5000, True, True, True)
    stream = U.encode_rawx(U.RawxEpoch(tow0 + 18.0, 2300, 18, False, (meas,)))
    for k in (1, 2, 3):
        data = U.lnav_subframe_data(k, tow0 // 6 + k, 2300, EPH)
        stream += U.encode_rxm_sfrbx(EPH.prn, U.lnav_sfrbx_dwrds(data))
    data = U.lnav_subframe_data(4, tow0 // 6 + 4, 2300, iono_utc=HUI)
    stream += U.encode_rxm_sfrbx(EPH.prn, U.lnav_sfrbx_dwrds(data))
    stream += U.encode_rawx(U.RawxEpoch(tow0 + 24.0, 2300, 18, False, (meas,)))
    header, recs = convbin_nav(tmp_path, stream)
    assert set(recs) == {EPH.prn}
    assert_rinex_matches(recs[EPH.prn], EPH, list(LSB))
    got = dict(zip(RINEX, recs[EPH.prn], strict=True))
    assert got["health"] == EPH.health and got["l2_code"] == EPH.l2_code
    # the fit interval flag: RTKLIB 2.4.3's decode_subfrm2 writes 4 (h) for flag 0 and 0 for
    # flag 1 (">4 h"); the receiver's stream (flag 0) reads 4 in the test above
    assert got["l2p_flag"] == EPH.l2p_flag and got["fit_h"] == 0.0
    ion = {s[:4]: [float(s[5 + 12 * k:17 + 12 * k].replace("D", "E")) for k in range(4)]
           for s in header if "IONOSPHERIC CORR" in s}
    lsb_a = (2.0**-30, 2.0**-27, 2.0**-24, 2.0**-24)
    lsb_b = (2.0**11, 2.0**14, 2.0**16, 2.0**16)
    for got_v, want, lsb in zip(ion["GPSA"] + ion["GPSB"], HUI.alpha + HUI.beta, lsb_a + lsb_b,
                                strict=True):
        # RINEX prints 4 significant digits: the larger of half an LSB and that rounding
        assert abs(got_v - want) <= max(lsb / 2, 5e-4 * abs(want)) * (1 + 1e-6), (got_v, want)
    # UTC (GPUT: A0, A1, tot, WNt as a full week) and the leap seconds; RTKLIB 2.4.3 reads only
    # delta tLS of page 18's leap-second fields (decode_subfrm4), so only that one is compared
    gput = next(s for s in header if "TIME SYSTEM CORR" in s and s.startswith("GPUT"))
    a0, a1, tot, wnt = (float(x.replace("D", "E")) for x in gput[4:60].split())
    assert abs(a0 - HUI.utc_a0_s) <= 2.0**-31 and abs(a1 - HUI.utc_a1_sps) <= 2.0**-51
    assert tot == HUI.utc_tow_s and wnt == 2300
    leap = next(s for s in header if "LEAP SECONDS" in s)
    assert int(leap[:6]) == HUI.leap_s
    assert math.isfinite(got["ttr"])
