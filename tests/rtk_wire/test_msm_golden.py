"""RTCM 3 MSM4 / MSM7 (1074 / 1077), 1006 and 1033: golden frames that pyrtcm parses to the
values the spec's scale factors give (RTCM 10403.3 §3.5.12, Tables 3.5-74/75/78/79/80, §3.5.3,
§3.5.6), a broken-frame corpus the decoder counts and never raises on, and the nav computer's
driver producing the same observations from an MSM as from a 1004."""

import math

import pytest
from pyrtcm import RTCMReader

from archytas.contracts import rtcm3 as R
from nav_computer.drivers.rtcm import RtcmDriver

LIGHT_MS = 299_792.458  # m, c x 1 ms
SATS = (
    R.RtcmSatObs(7, 21000000.123456, 21000003.4565, 0, 45.25, half_cycle=False, lock_time_s=700.0,
                 phaserange_rate_mps=-512.3456),
    R.RtcmSatObs(12, 23456789.86, None, 0, 40.0, half_cycle=True, lock_time_s=0.5,
                 phaserange_rate_mps=None),
    R.RtcmSatObs(3, 22000000.0, 21999900.0, 0, 38.0, half_cycle=True, lock_time_s=3.0,
                 phaserange_rate_mps=10.0),
)
OBS = R.RtcmObservations(1, 345600.5, SATS)
POS = R.StationPosition(1, (-2708030.1234, -4276170.5678, 3782610.9012), antenna_height_m=1.8)
DESC = R.StationDescriptor(1, "ADVNULLANTENNA  NONE", 0, "", "ARCHYTAS GPS L1 EMULATOR",
                           "archytas-gnss 1", "0001")

# generated once by the encoder, checked field by field against pyrtcm below; a change of the
# bit layout breaks them
GOLDEN_1074 = bytes.fromhex(
    "d3002f4320015265c7d00000110800000000000020000000749464e624323e4a3867e722b7fe943fa284d0000"
    "03fa59ada006d77d1")
GOLDEN_1077 = bytes.fromhex(
    "d300414350015265c7d00000110800000000000020000000749464e000624323e400af80200028e10cfcd522b5"
    "2ff4a1cf450978000003b9ea27acc16a500000394040007bb180")
GOLDEN_1006 = bytes.fromhex("d300153ee0010239b1e3654eb60b34273208ce9c9e5446509c7ab0")
GOLDEN_1033 = bytes.fromhex(
    "d30048409001144144564e554c4c414e54454e4e4120204e4f4e45000018415243485954415320475053204c31"
    "20454d554c41544f520f61726368797461732d676e7373203104303030315729ea")


def _df407_table(i: int) -> int:
    """RTCM 10403.3 Table 3.5-75 as printed: minimum lock time (ms) of DF407 indicator i."""
    rows = [(0, 63, 1, 0), (64, 95, 2, -64), (96, 127, 4, -256), (128, 159, 8, -768),
            (160, 191, 16, -2048), (192, 223, 32, -5120), (224, 255, 64, -12288),
            (256, 287, 128, -28672), (288, 319, 256, -65536), (320, 351, 512, -147456),
            (352, 383, 1024, -327680), (384, 415, 2048, -720896), (416, 447, 4096, -1572864),
            (448, 479, 8192, -3407872), (480, 511, 16384, -7340032),
            (512, 543, 32768, -15728640), (544, 575, 65536, -33554432),
            (576, 607, 131072, -71303168), (608, 639, 262144, -150994944),
            (640, 671, 524288, -318767104), (672, 703, 1048576, -671088640)]
    for lo, hi, a, b in rows:
        if lo <= i <= hi:
            return a * i + b
    return 67108864


def test_lock_time_tables_match_the_spec():
    # DF402 (Table 3.5-74): 0 below 32 ms, i for 2^(i+4) <= t < 2^(i+5) ms, 15 from 524 288 ms
    assert [R.msm4_lock_indicator(t) for t in (0, 31, 32, 63, 64, 1000, 524287, 524288, 1e9)] \
        == [0, 0, 1, 1, 2, 5, 14, 15, 15]
    for i in range(1, 16):
        assert R.msm4_lock_time_min_ms(i) == 2 ** (i + 4)
    # DF407 (Table 3.5-75): every indicator's minimum maps back to it; one ms less is below
    for i in range(705):
        t = _df407_table(i)
        assert R.msm7_lock_time_min_ms(i) == t
        assert R.msm7_lock_indicator(t) == i
        if 0 < i < 704:
            assert R.msm7_lock_indicator(t - 1) == i - 1
    assert R.msm7_lock_indicator(10**9) == 704


@pytest.mark.parametrize("msg_type, golden", [(1074, GOLDEN_1074), (1077, GOLDEN_1077)])
def test_msm_golden_and_pyrtcm_fields(msg_type, golden):
    f = R.encode_msm(OBS, msg_type)
    assert f == golden
    m = RTCMReader.parse(f)  # validates the CRC
    assert m.identity == str(msg_type) and m.DF003 == 1 and m.DF004 == 345600500
    assert m.NSat == 3 and m.NSig == 1 and m.NCell == 3
    assert m.DF395 == 1 << 30  # signal mask: signal ID 2 (L1 C/A) only
    ext = msg_type == 1077
    # pyrtcm orders by PRN: 3, 7, 12; its fields are in ms (DF398, fine ranges)
    by_prn = {s.prn: s for s in SATS}
    pr_tol = (2.0**-30 if ext else 2.0**-25) * LIGHT_MS  # half a fine-pseudorange LSB
    cp_tol = (2.0**-32 if ext else 2.0**-30) * LIGHT_MS
    for i, prn in enumerate((3, 7, 12), start=1):
        s = by_prn[prn]
        assert int(getattr(m, f"PRN_{i:02d}")) == prn
        rough = getattr(m, f"DF397_{i:02d}") + getattr(m, f"DF398_{i:02d}")
        fpr = getattr(m, f"DF405_{i:02d}" if ext else f"DF400_{i:02d}")
        fcp = getattr(m, f"DF406_{i:02d}" if ext else f"DF401_{i:02d}")
        assert (rough + fpr) * LIGHT_MS == pytest.approx(s.pr_m, abs=pr_tol)
        if s.phaserange_m is None:  # most negative value = invalid
            assert fcp == pytest.approx(-(2.0**23) * 2.0**-31 if ext else -(2.0**21) * 2.0**-29)
        else:
            assert (rough + fcp) * LIGHT_MS == pytest.approx(s.phaserange_m, abs=cp_tol)
        assert getattr(m, f"DF420_{i:02d}") == int(s.half_cycle)
        assert getattr(m, f"CELLSIG_{i:02d}") == "1C"
        lock = getattr(m, f"DF407_{i:02d}" if ext else f"DF402_{i:02d}")
        assert lock == (R.msm7_lock_indicator if ext else R.msm4_lock_indicator)(
            s.lock_time_s * 1000.0)
        cnr = getattr(m, f"DF408_{i:02d}" if ext else f"DF403_{i:02d}")
        assert cnr == pytest.approx(s.cnr_dbhz, abs=1 / 32 if ext else 0.5)
        if ext:
            rate = getattr(m, f"DF399_{i:02d}")
            if s.phaserange_rate_mps is None:
                assert rate == -8192
            else:
                assert rate + getattr(m, f"DF404_{i:02d}") == pytest.approx(
                    s.phaserange_rate_mps, abs=5e-5)
    out = R.RtcmDecoder().feed(f)
    assert isinstance(out, R.RtcmObservations) and out.msg_type == msg_type
    assert [s.prn for s in out.sats] == [3, 7, 12]
    for s in out.sats:
        ref = by_prn[s.prn]
        assert s.pr_m == pytest.approx(ref.pr_m, abs=pr_tol)
        assert (s.phaserange_m is None) == (ref.phaserange_m is None)
        assert s.half_cycle == ref.half_cycle
        assert s.lock_time_s <= ref.lock_time_s
    assert R.encode_msm(out, msg_type) == f  # the decoded message re-encodes byte for byte


def test_1006_and_1033_golden_and_pyrtcm_fields():
    f = R.encode_1006(POS)
    assert f == GOLDEN_1006
    m = RTCMReader.parse(f)
    assert m.identity == "1006" and m.DF028 == pytest.approx(1.8, abs=5e-5)  # 0.1 mm LSB
    assert [m.DF025, m.DF026, m.DF027] == pytest.approx(list(POS.arp_ecef_m), abs=5e-5)
    got = R.RtcmDecoder().feed(f)
    assert got.antenna_height_m == pytest.approx(1.8) and got.arp_ecef_m == pytest.approx(
        POS.arp_ecef_m, abs=5e-5)
    f = R.encode_1033(DESC)
    assert f == GOLDEN_1033
    m = RTCMReader.parse(f)
    assert m.identity == "1033" and m.DF029 == 20 and m.DF227 == 24 and m.DF231 == 4
    assert R.RtcmDecoder().feed(f) == DESC


def test_encoders_refuse_bad_input_with_the_reason():
    with pytest.raises(ValueError, match="duplicate PRN"):
        R.encode_msm(R.RtcmObservations(1, 0.0, (SATS[0], SATS[0])), 1077)
    with pytest.raises(ValueError, match="outside 1-32"):
        R.encode_msm(R.RtcmObservations(1, 0.0, (SATS[0]._replace(prn=40),)), 1074)
    with pytest.raises(ValueError, match="0-254 ms"):
        R.encode_msm(R.RtcmObservations(1, 0.0, (SATS[0]._replace(pr_m=8e7),)), 1074)
    with pytest.raises(ValueError, match="lock_time_s"):
        R.encode_msm(R.RtcmObservations(1, 0.0, (SATS[0]._replace(lock_time_s=math.nan),)), 1074)
    with pytest.raises(ValueError, match="MSM type"):
        R.encode_msm(OBS, 1075)
    with pytest.raises(ValueError, match="antenna_height_m"):
        R.encode_1006(R.StationPosition(1, POS.arp_ecef_m))
    with pytest.raises(ValueError, match="DF028"):
        R.encode_1006(R.StationPosition(1, POS.arp_ecef_m, antenna_height_m=7.0))
    with pytest.raises(ValueError, match="longer than"):
        R.encode_1033(R.StationDescriptor(1, "X" * 40))


def test_phaserange_beyond_the_fine_field_is_sent_invalid():
    far = SATS[0]._replace(phaserange_m=SATS[0].pr_m + 1500.0)  # 2^-8 ms = 1171 m + rough 292 m
    for t in (1074, 1077):
        out = R.RtcmDecoder().feed(R.encode_msm(R.RtcmObservations(1, 0.0, (far,)), t))
        assert out.sats[0].phaserange_m is None and out.sats[0].pr_m == pytest.approx(far.pr_m,
                                                                                    abs=0.01)


def _bad_corpus(good: bytes) -> dict[str, bytes]:
    payload = good[3:-3]
    return {
        "bad_checksum": good[:-1] + bytes([good[-1] ^ 0x01]),
        "truncated": good[:-4],
        "bad_length": good + b"\x00",  # one byte more than the header says
        "short_payload": R.frame(payload[:-1]),  # valid CRC, one byte short for its masks
        "long_payload": R.frame(payload + b"\x00"),  # valid CRC, one byte too many
    }


@pytest.mark.parametrize("good", [GOLDEN_1074, GOLDEN_1077, GOLDEN_1006, GOLDEN_1033])
def test_broken_frames_counted_never_raised(good):
    d = R.RtcmDecoder()
    for fr in _bad_corpus(good).values():
        assert d.feed(fr) is None
    assert d.accepted == 0
    assert d.rejected == {"bad_checksum": 1, "truncated": 1, "bad_length": 3}
    assert d.feed(good) is not None and d.accepted == 1


def test_msm_with_inconsistent_masks_is_refused():
    payload = bytearray(GOLDEN_1077[3:-3])
    # clear the satellite mask (bits 73..136): no satellite, a length that cannot be right
    v = int.from_bytes(payload, "big")
    n = len(payload) * 8
    v &= ~(((1 << 64) - 1) << (n - 137))
    d = R.RtcmDecoder()
    assert d.feed(R.frame(v.to_bytes(len(payload), "big"))) is None
    # a cell mask with a cell fewer than satellites x signals: the length no longer matches
    v = int.from_bytes(GOLDEN_1074[3:-3], "big")
    n = len(GOLDEN_1074[3:-3]) * 8
    v &= ~(1 << (n - 169 - 3))  # first cell-mask bit
    assert d.feed(R.frame(v.to_bytes(n // 8, "big"))) is None
    assert d.rejected == {"bad_length": 2}
    for junk in (b"", b"\xd3", GOLDEN_1077[:10], None, R.frame(b"\x43")):
        assert d.feed(junk) is None  # never raises


def test_driver_gives_the_same_observations_for_1004_and_msm():
    """The nav computer's RTCM driver: 1004, 1074 and 1077 of one epoch give the same satellites,
    pseudoranges within the coarser message's resolution (1004 DF011 0.02 m, MSM4 2^-24 ms =
    1.8 cm), the same phase validity; 1006 gives the station position, 1033 passes through."""
    obs = R.RtcmObservations(1, 345600.5, tuple(s._replace(half_cycle=False) for s in SATS))
    t0 = 2423 * 604800.0 + 345000.0
    got = {}
    for t in (1004, 1074, 1077):
        drv = RtcmDriver(t0)
        fr = R.encode_1006(POS) + R.encode_1033(DESC) + (
            R.encode_1004(obs) if t == 1004 else R.encode_msm(obs, t))
        out = drv.feed(fr)
        kinds = [type(m).__name__ for _, m in out]
        assert kinds == ["StationPosition", "StationDescriptor", "RtcmObservations"]
        assert all(tt == pytest.approx(2423 * 604800.0 + 345600.5) for tt, _ in out)
        got[t] = {s.prn: s for s in out[-1][1].sats}
        assert out[0][1].arp_ecef_m == pytest.approx(POS.arp_ecef_m, abs=5e-5)
    for prn in (3, 7, 12):
        for t in (1074, 1077):
            assert got[t][prn].pr_m == pytest.approx(got[1004][prn].pr_m, abs=0.02)
            assert (got[t][prn].phaserange_m is None) == (got[1004][prn].phaserange_m is None)
            if got[t][prn].phaserange_m is not None:
                assert got[t][prn].phaserange_m == pytest.approx(got[1004][prn].phaserange_m,
                                                                 abs=0.011)
