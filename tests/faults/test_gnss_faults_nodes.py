"""GNSS and DGPS-link faults through the emulator nodes' own loop, no bus:
``RoverEmulator`` / ``StationEmulator`` fed a fake truth stream (10 Hz, straight and level east
at 50 m/s, 300 m over the seed's origin), their frames collected from a list publisher together
with the truth time at which each was published, and decoded with the shared decoders
(``UbxDecoder`` / ``RtcmDecoder``: pyubx2 / pyrtcm underneath).  Reference values: the fault's
definition (contracts.faults, docs/faults.md) and a clean twin run from the same seed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from archytas.contracts import rtcm3, ubx
from archytas.contracts.faults import encode_command, inject, validate_fault
from archytas.contracts.truth import TruthState
from archytas.faults import FaultBoard
from archytas.frames import ecef_to_enu_matrix, enu_to_ecef, geodetic_to_ecef
from archytas.gnss.ephemeris import sat_position_ecef
from archytas.scenario import Fault, load_scenario
from emulators.gps_receiver.node import RoverEmulator
from emulators.reference_station.node import StationEmulator

BASE_SC = load_scenario("half-doublet")
T0 = BASE_SC.time.start_gps.seconds
WEEK = int(T0 // 604_800)
LAT, LON = math.radians(45.0), math.radians(45.0)
R_ENU = ecef_to_enu_matrix(LAT, LON)
TRUTH_HZ = 10


def scenario(*faults: Fault):
    """The half-doublet scenario's time, seed and station (45 N 45 E); GNSS settings stated;
    no datalink latency (the faults' timing is read off the frames' publication times)."""
    gnss = replace(BASE_SC.gnss, profile="thesis-1994", rate_hz=1.0, elevation_mask_deg=5.0,
                   correction_latency_s=0.0)
    site = replace(BASE_SC.reference_station, lat_deg=45.0, lon_deg=45.0, alt_m=0.0)
    return replace(BASE_SC, faults=tuple(faults), gnss=gnss, reference_station=site)


def truth(t_s: float, roll_rad: float = 0.0) -> TruthState:
    pos = enu_to_ecef(np.array([50.0 * t_s, 0.0, 300.0]), LAT, LON, 0.0)
    vel = tuple(float(v) for v in R_ENU.T @ np.array([50.0, 0.0, 0.0]))
    g = T0 + t_s
    p = tuple(float(v) for v in pos)
    lat, lon = LAT, LON + 50.0 * t_s / (6.39e6 * math.cos(LAT))
    return TruthState(t_s, int(g // 604_800), g % 604_800, lat, lon, 300.0, p, vel,
                      (50.0, 0.0, 0.0),
                      lat, lon, 300.0, p, vel, roll_rad, 0.0, math.pi / 2, (0.0, 0.0, 0.0),
                      (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), 50.0, 0.0, 0.5, False, 0)


class ListPub:
    """Records (truth t_s at publication, frame)."""

    def __init__(self):
        self.now = 0.0
        self.sent: list[tuple[float, bytes]] = []

    def put(self, b: bytes) -> None:
        self.sent.append((self.now, bytes(b)))


def feed(emu, duration_s: float, roll_rad=lambda t: 0.0, hook=None) -> ListPub:
    pub = emu.pub.publisher
    for k in range(int(duration_s * TRUTH_HZ) + 1):
        t = k / TRUTH_HZ
        pub.now = t
        if hook is not None:
            hook(emu, t)
        emu.on_truth(truth(t, roll_rad(t)))
    emu.finish()
    return pub


def rover(*faults: Fault, duration_s: float = 8.0, **kw) -> tuple[RoverEmulator, ListPub]:
    emu = RoverEmulator(scenario(*faults), ListPub())
    return emu, feed(emu, duration_s, **kw)


def station(*faults: Fault, duration_s: float = 8.0, **kw) -> tuple[StationEmulator, ListPub]:
    emu = StationEmulator(scenario(*faults), ListPub())
    return emu, feed(emu, duration_s, **kw)


def ubx_msgs(pub: ListPub, dec: ubx.UbxDecoder | None = None):
    dec = dec or ubx.UbxDecoder()
    return [(t, m) for t, f in pub.sent if (m := dec.feed(f)) is not None]


def rtcm_msgs(pub: ListPub, dec: rtcm3.RtcmDecoder | None = None):
    dec = dec or rtcm3.RtcmDecoder()
    return [(t, m) for t, f in pub.sent if (m := dec.feed(f)) is not None]


def by_itow_epoch(pub: ListPub, cls) -> dict:
    """Messages of type ``cls`` (NAV-PVT, NAV-TIMEGPS, ...) by true epoch second (their iTOW)."""
    return {round(m.itow_ms / 1000.0 - T0 % 604_800): m for _, m in ubx_msgs(pub)
            if isinstance(m, cls)}


def rawx_by_epoch(pub: ListPub) -> dict[int, ubx.RawxEpoch]:
    """RAWX by true epoch second (rcvTow within 1 ms of the second: thesis clock starts at 0)."""
    return {round(m.rcv_tow_s - T0 % 604_800): m for _, m in ubx_msgs(pub)
            if isinstance(m, ubx.RawxEpoch)}


def obs_by_epoch(pub: ListPub) -> dict[int, rtcm3.RtcmObservations]:
    return {round(m.tow_s - T0 % 604_800): m for _, m in rtcm_msgs(pub)
            if isinstance(m, rtcm3.RtcmObservations)}


# ------------------------------------------------------------------ rover wire


def test_rover_off_drops_output_then_new_locks():
    emu, pub = rover(Fault("gps_receiver", "off", 3.0, 3.0, {}))
    got = rawx_by_epoch(pub)
    assert sorted(got) == [0, 1, 2, 6, 7, 8]
    assert all(m.locktime_ms == 0 for m in got[6].meas) and all(m.locktime_ms == 2000
                                                                for m in got[2].meas)
    r = emu.report()
    assert r["link"]["dropped_off"] == r["frames_produced"] - r["frames_published"] > 0
    ev = [(t, what) for t, what, fid in r["fault_events"] if fid == "timeline-0"]
    assert ev == [(3.0, "start"), (6.0, "end")]
    assert r["faults_scheduled"][0]["start_s"] == 3.0 and r["faults_scheduled"][0]["end_s"] == 6.0


def test_rover_garbage_rejected_by_the_decoder_and_counted():
    emu, pub = rover(Fault("gps_receiver", "garbage", 2.0, 2.0, {}), duration_s=5.0)
    dec = ubx.UbxDecoder()
    ubx_msgs(pub, dec)
    n_garbage = emu.pub.stats["garbage"]
    assert n_garbage >= 8  # two epochs of >= 4 frames
    assert sum(dec.rejected.values()) == n_garbage and dec.accepted == len(pub.sent) - n_garbage
    assert sorted(rawx_by_epoch(pub)) == [0, 1, 4, 5]


def test_rover_intermittent_cycles():
    """on_s 1, off_s 2 from t = 1 for 6 s: each cycle starts off -> epochs 1, 2 off, 3 on,
    4, 5 off, 6 on."""
    _, pub = rover(Fault("gps_receiver", "intermittent", 1.0, 6.0, {"on_s": 1.0, "off_s": 2.0}))
    assert sorted(rawx_by_epoch(pub)) == [0, 3, 6, 7, 8]


def test_rover_stuck_on_the_wire():
    emu, pub = rover(Fault("gps_receiver", "stuck", 2.0, 3.0, {}), duration_s=6.0)
    got = rawx_by_epoch(pub)
    assert [m.pr_m for m in got[3].meas] == [m.pr_m for m in got[2].meas] == [m.pr_m
                                                                              for m in got[4].meas]
    assert got[4].rcv_tow_s - got[2].rcv_tow_s == pytest.approx(2.0, abs=1e-6)
    assert [m.pr_m for m in got[5].meas] != [m.pr_m for m in got[4].meas]
    assert emu.report()["fault_stuck_epochs"] == 3


def test_rover_body_mask_follows_the_bank_from_truth():
    """Body sector 180..360, max 0 deg above the wing plane: level flight (truth roll 0) hides
    nothing; a 30 deg right bank from t = 3 (truth roll) hides the low northern satellites."""
    f = Fault("gps_receiver", "sky_mask", 0.0, 0.0, {"mode": "sector", "az_from_deg": 180.0,
                                                      "az_to_deg": 360.0, "max_elev_deg": 0.0,
                                                      "frame": "body"})
    _, clean = rover(duration_s=5.0, roll_rad=lambda t: math.radians(30.0) if t >= 3 else 0.0)
    _, pub = rover(f, duration_s=5.0, roll_rad=lambda t: math.radians(30.0) if t >= 3 else 0.0)
    c, b = rawx_by_epoch(clean), rawx_by_epoch(pub)
    ids = {k: {m.sv_id for m in v.meas} for k, v in b.items()}
    cids = {k: {m.sv_id for m in v.meas} for k, v in c.items()}
    assert ids[2] == cids[2]
    hidden = cids[4] - ids[4]
    assert hidden and ids[4] <= cids[4] and ids[4] == ids[5]


def test_rover_spoofing_nav_pvt():
    """NAV-PVT of a spoofed rover (200 m north from t = 2) is 200 m north of the clean twin's
    (5 cm: NAV-PVT lat/lon in 1e-7 deg ~ 1 cm, height in mm)."""
    _, clean = rover(duration_s=4.0)
    _, pub = rover(
        Fault("gps_receiver", "spoofing", 2.0, 0.0, {"offset_n_m": 200.0, "rate_e_mps": 0.0}),
        duration_s=4.0,
    )

    def pvts(p):
        return [m for _, m in ubx_msgs(p) if isinstance(m, ubx.NavPvt)]

    def ecef(m):
        return geodetic_to_ecef(math.radians(m.lat_deg), math.radians(m.lon_deg), m.height_m)

    for k, (a, b) in enumerate(zip(pvts(clean), pvts(pub), strict=False)):
        d_enu = R_ENU @ (ecef(b) - ecef(a))
        assert np.allclose(d_enu, [0.0, 200.0 if k >= 2 else 0.0, 0.0], atol=0.05), (k, d_enu)


def test_runtime_command_applies_at_its_start_time():
    """A runtime inject (the JSON of ``archytas fault``) submitted at t = 1 with start_s = 3:
    applied from epoch 3 exactly, as the timeline would (fast-mode determinism)."""
    _, clean = rover(duration_s=5.0)
    cmd = encode_command(inject(validate_fault("constellation", "sat_clock_step", 3.0, 0.0,
                                               {"prn": 6, "step_m": 30.0}, fault_id="cli-1")))

    def hook(emu, t):
        if t == 1.0:
            assert emu.board.submit(cmd)

    _, pub = rover(duration_s=5.0, hook=hook)
    c, b = rawx_by_epoch(clean), rawx_by_epoch(pub)
    for k in range(6):
        pa = {m.sv_id: m.pr_m for m in c[k].meas}
        pb = {m.sv_id: m.pr_m for m in b[k].meas}
        # RAWX pr is a double
        assert pb[6] - pa[6] == pytest.approx(30.0 if k >= 3 else 0.0, abs=0.01)


# ------------------------------------------------------------------ station / DGPS link


def test_station_clock_step_on_1004():
    """Constellation step seen by the station: +30 m on that PRN's 1004 pseudorange and
    phaserange (DF011 0.02 m, DF012 0.5 mm quantisation)."""
    _, clean = station(duration_s=4.0)
    _, pub = station(Fault("constellation", "sat_clock_step", 2.0, 0.0, {"prn": 6, "step_m": 30.0}),
                     duration_s=4.0)
    c, b = obs_by_epoch(clean), obs_by_epoch(pub)
    for k in range(5):
        sa = {s.prn: s for s in c[k].sats}
        sb = {s.prn: s for s in b[k].sats}
        want = 30.0 if k >= 2 else 0.0
        assert sb[6].pr_m - sa[6].pr_m == pytest.approx(want, abs=0.021)
        assert sb[6].phaserange_m - sa[6].phaserange_m == pytest.approx(want, abs=0.021)
        assert all(sb[p].pr_m == sa[p].pr_m for p in sa if p != 6)


def test_corrections_stale_sends_nothing_after_start():
    emu, pub = station(Fault("dgps_link", "corrections_stale", 3.0, 3.0, {}))
    assert all(not (3.0 <= t < 6.0) for t, _ in pub.sent)
    assert sorted(obs_by_epoch(pub)) == [0, 1, 2, 6, 7, 8]
    assert emu.report()["link"]["dropped_off"] > 0


def test_corrections_corrupt_fail_the_crc_and_are_counted():
    emu, pub = station(Fault("dgps_link", "corrections_corrupt", 2.0, 3.0, {"probability": 1.0,
                                                                            "n_bits": 1}))
    dec = rtcm3.RtcmDecoder()
    msgs = rtcm_msgs(pub, dec)
    n_bad = emu.pub.stats["corrupted"]
    in_window = sum(1 for t, _ in pub.sent if 2.0 <= t < 5.0)
    assert n_bad == in_window > 0
    assert sum(dec.rejected.values()) == n_bad and dec.accepted == len(pub.sent) - n_bad
    assert dec.rejected["bad_checksum"] >= 0.8 * n_bad  # the rest: flipped preamble/length bits
    assert sorted({round(m.tow_s - T0 % 604_800) for _, m in msgs
                   if isinstance(m, rtcm3.RtcmObservations)}) == [0, 1, 5, 6, 7, 8]


def test_corrections_delayed():
    """delay_s 2.5 from t = 2: each frame published at the first truth sample >= its epoch
    + 2.5 s (truth at 10 Hz), order kept; the frames before the fault on time."""
    emu, pub = station(Fault("dgps_link", "corrections_delayed", 2.0, 0.0, {"delay_s": 2.5}))
    obs = [(t, m) for t, m in rtcm_msgs(pub) if isinstance(m, rtcm3.RtcmObservations)]
    # epochs 0..8; those due after the run's end (6, 7, 8: due 8.5-10.5 s) are still in the
    # link when it stops: counted in flight, never sent after the receivers stopped
    assert len(obs) == 6
    assert emu.report()["frames_in_flight_at_end"] >= 3
    for t_pub, m in obs:
        k = round(m.tow_s - T0 % 604_800)
        due = k + (2.5 if k >= 2 else 0.0)
        assert t_pub == pytest.approx(due, abs=1e-9)
    assert [round(m.tow_s - T0 % 604_800) for _, m in obs] == list(range(9))[: len(obs)]


def test_wrong_station_position_on_1005():
    """dn 10 m for t in [3, 5): a 1005 at t = 3 (not 10 s later) announcing the ARP 10 m north
    (0.1 mm DF025-027), the surveyed ARP again at t = 5; 1004 pseudoranges untouched."""
    emu, pub = station(Fault("reference_station", "wrong_station_position", 3.0, 2.0,
                             {"dn_m": 10.0}))
    _, clean = station()
    arps = [(t, np.array(m.arp_ecef_m)) for t, m in rtcm_msgs(pub)
            if isinstance(m, rtcm3.StationPosition)]
    assert [t for t, _ in arps] == [0.0, 3.0, 5.0]
    true = emu.enc.arp_ecef_m
    assert np.allclose(R_ENU @ (arps[1][1] - true), [0.0, 10.0, 0.0], atol=2e-4)
    assert np.allclose(arps[0][1], true, atol=2e-4) and np.allclose(arps[2][1], true, atol=2e-4)
    c, b = obs_by_epoch(clean), obs_by_epoch(pub)
    assert all([s.pr_m for s in c[k].sats] == [s.pr_m for s in b[k].sats] for k in c)


def test_bad_ephemeris_on_1019():
    """along 100 m on PRN 6 for t in [2, 5): a 1019 with a new IODE at t = 2 whose orbit is
    100 m (+-5 m) from the clean broadcast, the clean one again at t = 5; 1004 untouched."""
    _, pub = station(Fault("constellation", "bad_ephemeris", 2.0, 3.0, {"prn": 6,
                                                                        "along_m": 100.0}))
    _, clean = station()
    ephs = [(t, m) for t, m in rtcm_msgs(pub) if isinstance(m, rtcm3.GpsEphemerisMsg)
            and m.prn == 6]
    assert [t for t, _ in ephs] == [0.0, 2.0, 5.0]
    e = [m.to_ephemeris(WEEK) for _, m in ephs]
    assert e[1].iode != e[0].iode and e[2].iode == e[0].iode
    d = np.linalg.norm(sat_position_ecef(e[1], T0 + 3) - sat_position_ecef(e[0], T0 + 3))
    assert d == pytest.approx(100.0, abs=5.0)
    assert e[2] == e[0]
    c, b = obs_by_epoch(clean), obs_by_epoch(pub)
    assert all([s.pr_m for s in c[k].sats] == [s.pr_m for s in b[k].sats] for k in c)


def test_station_report_has_the_board():
    emu, _ = station(Fault("dgps_link", "corrections_stale", 1.0, 1.0, {}), duration_s=3.0)
    r = emu.report()
    assert r["faults_scheduled"][0]["type"] == "corrections_stale"
    assert [e[:2] for e in r["fault_events"]] == [[1.0, "start"], [2.0, "end"]]
    assert r["frames_published"] == r["link"]["sent"] < r["frames_produced"]


def test_faults_of_other_targets_are_refused_by_each_node():
    """The rover's board does not take dgps_link faults, the station's not spoofing."""
    b = FaultBoard("gps_receiver", scenario(Fault("dgps_link", "corrections_stale", 0.0, 0.0, {})))
    assert b.refused["not_my_target"] == 1 and not b.scheduled()
    b = FaultBoard("reference_station", scenario(Fault("gps_receiver", "spoofing", 0.0, 0.0, {})))
    assert b.refused["not_my_target"] == 1


def test_station_frames_leave_the_datalink_latency_after_their_epoch():
    # GIVEN the station with the default 1 s correction latency (scenario gnss.correction_latency_s)
    sc = scenario()
    sc = replace(sc, gnss=replace(sc.gnss, correction_latency_s=1.0))
    emu = StationEmulator(sc, ListPub())
    # WHEN 6 s of truth are fed
    pub = feed(emu, 6.0)
    # THEN every 1004 goes out 1 s (to the truth step, 5 ms) after the epoch it tags, and the
    # frames still in the link when the run ends (epoch 6) are counted, not sent
    obs = [(t, m) for t, m in rtcm_msgs(pub) if isinstance(m, rtcm3.RtcmObservations)]
    assert len(obs) == 6
    for t, m in obs:
        tag_rel = (m.tow_s - (T0 % 604_800.0)) % 604_800.0
        assert t - tag_rel == pytest.approx(1.0, abs=0.006)
    assert emu.report()["frames_in_flight_at_end"] > 0


@pytest.mark.parametrize("keep_lock", [True, False])
def test_rover_cycle_slips_added_to_the_carrier_only(keep_lock):
    """GIVEN a cycle_slip of 2.5 cycles on one satellite every 1 s from t = 3 s for 3 s (slips at
    3, 4, 5 s) THEN against the clean twin of the same seed that satellite's carrier phase is
    2.5, 5.0, 7.5 cycles longer from those epochs on (the fault's definition), its code and every
    other satellite bit-identical; keep_lock: lock time as the twin's, else restarted at each
    slip."""
    _, clean = rover(duration_s=8.0)
    c = rawx_by_epoch(clean)
    prn = c[0].meas[0].sv_id
    emu, pub = rover(Fault("gps_receiver", "cycle_slip", 3.0, 3.0,
                           {"prn": prn, "cycles": 2.5, "every_s": 1.0, "keep_lock": keep_lock}),
                     duration_s=8.0)
    f = rawx_by_epoch(pub)
    expected = {0: 0.0, 1: 0.0, 2: 0.0, 3: 2.5, 4: 5.0, 5: 7.5, 6: 7.5, 7: 7.5, 8: 7.5}
    for e, slip in expected.items():
        mc = {m.sv_id: m for m in c[e].meas}
        mf = {m.sv_id: m for m in f[e].meas}
        assert mc.keys() == mf.keys()
        for sv in mc:
            assert mf[sv].pr_m == mc[sv].pr_m
            if sv != prn:
                assert mf[sv] == mc[sv]
        assert mf[prn].cp_cycles - mc[prn].cp_cycles == pytest.approx(slip, abs=1e-6)
        if keep_lock or e < 3:
            assert mf[prn].locktime_ms == mc[prn].locktime_ms
        else:
            assert mf[prn].locktime_ms == 1000 * (e - min(e, 5))
    assert emu.report()["cycle_slips_injected"] == 3
