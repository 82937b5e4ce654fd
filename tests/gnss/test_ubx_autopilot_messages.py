"""The u-blox messages autopilot drivers read besides NAV-PVT: NAV-TIMEGPS, NAV-DOP (every epoch,
from the rover emulator), ACK-ACK/ACK-NAK, MON-VER and the CFG poll answers (on the GNSS bridge),
and NAV-PVT's hMSL from the EGM96 geoid.

References: byte layouts from the u-blox 8 / M8 receiver description (UBX-13003221), checked as
golden bytes and against ``pyubx2.UBXMessage(...).serialize()`` with the same fields (exact);
the geoid against NGA's EGM96 test points (``INTPT.DAT`` / ``OUTINTPT.DAT`` of the F477
program, the spherical-harmonic synthesis) within 0.1 m (the 15' grid's interpolation);
DOP identities (g^2 = p^2 + t^2, p^2 = h^2 + v^2, h^2 = n^2 + e^2) within the 0.01 quantization."""

from __future__ import annotations

import math

import pytest
from pyubx2 import GET, UBXMessage, UBXReader

from archytas.contracts import ubx as U

TG = U.NavTimeGps(itow_ms=295212000, ftow_ns=-1234, week=2300, leap_s=18, t_acc_ns=14)
# quarter values: pyubx2 scales by truncation (0.94 / 0.01 = 93.999... -> 93), ours rounds
DOP = U.NavDop(295212000, 1.75, 1.5, 0.75, 1.25, 1.0, 0.5, 0.25)

ST = U.NavStatus(295212000, 3, True, False, True, True, 31000, 45123)
# pyubx2 scales heading and cAcc by truncation (270 / 1e-5 -> 26999999): values it scales exactly
VN = U.NavVelNed(295212000, 1.25, -50.5, 0.75, 50.5, 50.25, 90.0, 0.25, 180.0)

GOLDEN = {
    "NAV-TIMEGPS": (U.encode_nav_timegps(TG),
                    "b56201201000e09398112efbfffffc0812070e0000009f1b",
                    UBXMessage("NAV", "NAV-TIMEGPS", GET, iTOW=295212000, fTOW=-1234, week=2300,
                               leapS=18, towValid=1, weekValid=1, leapSValid=1, tAcc=14)),
    "NAV-DOP": (U.encode_nav_dop(DOP),
                "b56201041200e0939811af0096004b007d00640032001900ef96",
                UBXMessage("NAV", "NAV-DOP", GET, iTOW=295212000, gDOP=1.75, pDOP=1.5,
                           tDOP=0.75, vDOP=1.25, hDOP=1.0, nDOP=0.5, eDOP=0.25)),
    "NAV-STATUS": (U.encode_nav_status(ST),
                   "b56201031000e0939811030d00001879000043b00000c415",
                   UBXMessage("NAV", "NAV-STATUS", GET, iTOW=295212000, gpsFix=3, gpsFixOk=1,
                              wknSet=1, towSet=1, ttff=31000, msss=45123)),
    "NAV-VELNED": (U.encode_nav_velned(VN),
                   "b56201122400e09398117d00000046ecffff4b000000ba130000a1130000405489001900000080a812013d32",
                   UBXMessage("NAV", "NAV-VELNED", GET, iTOW=295212000, velN=125, velE=-5050,
                              velD=75, speed=5050, gSpeed=5025, heading=90.0, sAcc=25,
                              cAcc=180.0)),
    "ACK-ACK": (U.encode_ack(0x06, 0x01, True), "b5620501020006010f38",
                UBXMessage("ACK", "ACK-ACK", GET, clsID=0x06, msgID=0x01)),
    "ACK-NAK": (U.encode_ack(0x06, 0x8A, False), "b56205000200068a97bc",
                UBXMessage("ACK", "ACK-NAK", GET, clsID=0x06, msgID=0x8A)),
    "CFG-MSG": (U.encode_cfg_msg_rates(0x01, 0x07, (0, 1, 0, 0, 0, 0)),
                "b56206010800010700010000000018e1",
                UBXMessage("CFG", "CFG-MSG", GET, msgClass=0x01, msgID=0x07, rateUART1=1)),
    "CFG-RATE": (U.encode_cfg_rate(1000, 1, 1), "b56206080600e803010001000139",
                 UBXMessage("CFG", "CFG-RATE", GET, measRate=1000, navRate=1, timeRef=1)),
    "CFG-PRT": (U.encode_cfg_prt_uart(1, 115200, 0x23, 0x01),
                "b5620600140001000000c008000000c201002300010000000000ca52",
                UBXMessage("CFG", "CFG-PRT", GET, portID=1, charLen=3, parity=4,
                           baudRate=115200, inUBX=1, inNMEA=1, inRTCM3=1, outUBX=1)),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_bytes_and_pyubx2(name):
    ours, golden, ref = GOLDEN[name]
    assert ours.hex() == golden
    if ref is not None:
        assert ours == ref.serialize()
    parsed = UBXReader.parse(ours)
    assert parsed.identity == name


def test_cfg_msg_answer_parses():
    m = UBXReader.parse(U.encode_cfg_msg_rates(0x01, 0x07, (0, 2, 0, 0, 0, 0)))
    assert (m.identity, m.msgClass, m.msgID, m.rateUART1, m.rateUSB) == ("CFG-MSG", 1, 7, 2, 0)
    with pytest.raises(ValueError, match="six"):
        U.encode_cfg_msg_rates(1, 7, (1,))


def test_mon_ver_fields():
    b = U.encode_mon_ver("ROM CORE 3.01 (107888)", "00080000", ("FWVER=SPG 3.01",
                                                                "PROTVER=18.00"))
    m = UBXReader.parse(b)
    assert m.swVersion.rstrip(b"\0") == b"ROM CORE 3.01 (107888)"
    assert m.hwVersion.rstrip(b"\0") == b"00080000"
    assert m.extension_02.rstrip(b"\0") == b"PROTVER=18.00"
    assert len(b) == 8 + 40 + 2 * 30
    with pytest.raises(ValueError, match="longer"):
        U.encode_mon_ver("x" * 30, "0008", ())


def test_decoder_round_trip_and_rejects():
    d = U.UbxDecoder()
    assert d.feed(U.encode_nav_timegps(TG)) == TG
    assert d.feed(U.encode_nav_status(ST)) == ST
    assert d.feed(U.encode_nav_velned(VN)) == VN
    back = d.feed(U.encode_nav_dop(DOP))
    assert back == DOP
    bad = U.frame(*U.NAV_DOP, b"\0" * 16)  # 2 bytes short of the definition
    assert d.feed(bad) is None and d.rejected["bad_length"] == 1
    # ACK and MON-VER are answers on the bridge, never on the rover's wire: unknown to the decoder
    assert d.feed(U.encode_ack(6, 1, True)) is None and d.rejected["unknown"] == 1


def test_dop_no_geometry_is_the_largest_value():
    m = UBXReader.parse(U.encode_nav_dop(U.NavDop(0, *([math.nan] * 3), math.inf,
                                                  *([math.nan] * 3))))
    assert m.pDOP == pytest.approx(655.35) and m.vDOP == pytest.approx(655.35)


# ---------------------------------------------------------------- geoid (NGA reference points)

NGA_EGM96 = [  # lat, lon (deg), N (m)
    (38.6281550, 269.7791550, -31.628),
    (-14.6212170, 305.0211140, -2.969),
    (46.8743190, 102.4487290, -43.575),
    (-23.6174460, 133.8747120, 15.871),
    (38.6254730, 359.9995000, 50.066),
    (-0.4667440, 0.0023000, 17.329),
]


@pytest.fixture(scope="module")
def geoid():
    from archytas.geoid import GeoidUnavailable, load_default

    try:
        return load_default()
    except GeoidUnavailable as exc:
        pytest.skip(f"no EGM96 grid on this machine: {exc}")


@pytest.mark.parametrize("lat, lon, n_ref", NGA_EGM96)
def test_geoid_against_nga(geoid, lat, lon, n_ref):
    assert geoid.undulation_m(lat, lon) == pytest.approx(n_ref, abs=0.1)
    assert geoid.undulation_m(lat, lon - 360.0) == pytest.approx(n_ref, abs=0.1)  # -180..180


def test_geoid_poles_and_bad_input(geoid):
    # NGA: EGM96 at the poles, N 13.606 m (north) and -29.534 m (south)
    assert geoid.undulation_m(90.0, 0.0) == pytest.approx(13.606, abs=0.01)
    assert geoid.undulation_m(-90.0, 123.0) == pytest.approx(-29.534, abs=0.01)
    for lat, lon in ((91.0, 0.0), (math.nan, 0.0), (0.0, math.inf)):
        with pytest.raises(ValueError):
            geoid.undulation_m(lat, lon)


def test_gtx_header_checked(tmp_path):
    from archytas.geoid import GeoidGrid

    p = tmp_path / "bad.gtx"
    p.write_bytes(b"\0" * 39)
    with pytest.raises(ValueError, match="header"):
        GeoidGrid.from_gtx(p)


def test_missing_grid_is_a_clear_error(tmp_path, monkeypatch):
    from archytas import geoid as G

    monkeypatch.setattr(G, "SEARCH_DIRS_DEFAULT", ())
    for var in ("ARCHYTAS_GEOID_DIR", "PROJ_DATA", "PROJ_LIB"):
        monkeypatch.setenv(var, str(tmp_path))
    G.load_default.cache_clear()
    try:
        with pytest.raises(G.GeoidUnavailable, match="proj-data"):
            G.load_default()
    finally:
        G.load_default.cache_clear()


# ---------------------------------------------------------------- the rover emulator's epochs


@pytest.fixture(scope="module")
def rover_epochs():
    from tests.helpers.gnss_frames import rover_frames

    by_epoch: dict[int, dict[str, object]] = {}
    for f in rover_frames(6.0):
        m = UBXReader.parse(f)
        if m.identity in ("NAV-PVT", "NAV-DOP", "NAV-TIMEGPS", "NAV-STATUS", "NAV-VELNED",
                          "RXM-RAWX"):
            by_epoch.setdefault(-1 if m.identity == "RXM-RAWX" else m.iTOW, {})[m.identity] = m
    by_epoch.pop(-1, None)
    return by_epoch


def test_epoch_carries_timegps_dop_status_velned(rover_epochs):
    assert len(rover_epochs) >= 6
    first_itow = min(rover_epochs)
    for itow, ep in rover_epochs.items():
        assert set(ep) == {"NAV-PVT", "NAV-DOP", "NAV-TIMEGPS", "NAV-STATUS", "NAV-VELNED"}, itow
        pvt, dop, tg = ep["NAV-PVT"], ep["NAV-DOP"], ep["NAV-TIMEGPS"]
        # THEN the DOP is the fix's (pDOP as in NAV-PVT) and internally consistent
        assert dop.pDOP == pytest.approx(pvt.pDOP, abs=0.011)
        assert dop.gDOP**2 == pytest.approx(dop.pDOP**2 + dop.tDOP**2, abs=0.05)
        assert dop.pDOP**2 == pytest.approx(dop.hDOP**2 + dop.vDOP**2, abs=0.05)
        assert dop.hDOP**2 == pytest.approx(dop.nDOP**2 + dop.eDOP**2, abs=0.05)
        # AND the time is the epoch's, on a whole second (1 Hz epochs on GPS-time boundaries)
        assert tg.towValid and tg.weekValid and tg.leapSValid
        assert (tg.iTOW + tg.fTOW * 1e-6) % 1000 == pytest.approx(0.0, abs=1e-6)
        assert tg.leapS == 9  # GPS - UTC in June 1994 (IERS Bulletin C)
        # AND NAV-STATUS / NAV-VELNED say what NAV-PVT says (cm/s against mm/s: 0.01 m/s)
        st, vn = ep["NAV-STATUS"], ep["NAV-VELNED"]
        assert (st.gpsFix, st.gpsFixOk, st.wknSet, st.towSet) == (3, 1, 1, 1)
        assert st.msss == itow - first_itow and st.ttff == 0  # a fix from the first epoch
        for a, b in (("velN", "velN"), ("velE", "velE"), ("velD", "velD"), ("gSpeed", "gSpeed")):
            assert getattr(vn, a) / 100 == pytest.approx(getattr(pvt, b) / 1000, abs=0.01)
        assert vn.heading == pytest.approx(pvt.headMot, abs=1e-4)
        assert vn.speed**2 == pytest.approx(vn.gSpeed**2 + vn.velD**2, rel=1e-3)


def test_hmsl_is_ellipsoid_height_minus_egm96(rover_epochs, geoid):
    for ep in rover_epochs.values():
        pvt = ep["NAV-PVT"]
        n = geoid.undulation_m(pvt.lat, pvt.lon)
        assert (pvt.height - pvt.hMSL) / 1000.0 == pytest.approx(n, abs=0.002)
        assert abs(n) > 0.1  # the site's undulation is not zero: the test can tell h from hMSL
