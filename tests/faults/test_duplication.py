"""The ``duplication`` fault: frames delivered twice, on CAN and on the Zenoh GNSS wires, and
the nav computer taking each only once.

References: ISO 11898-1's inconsistent message duplicates (a transmitter retransmits a frame
after an error flag that only some receivers raised: Rufino, Verissimo, Arroz, Almeida &
Rodrigues, FTCS-28, 1998); the fault's definition (contracts.faults); binomial bounds from the
stated probability; the nav computer's own clean run (byte-identical output)."""

from __future__ import annotations

import math
from dataclasses import replace

from archytas.contracts.imu_can import ImuWireSample, encode_sample
from archytas.faults import FaultBoard, rng_for
from archytas.faults.can_link import FaultyCanSender
from archytas.faults.zenoh_link import FaultyPublisher
from archytas.scenario import Fault, load_scenario
from tests.faults.test_links_and_effects import ListPub, _ubx_frame
from tests.helpers.nav_wiresim import WireSim, run_nav, scenario


class ListBus:
    def __init__(self):
        self.frames = []

    def send(self, msg):
        self.frames.append(msg)


def _can_run(faults, n_samples=400):
    sc = replace(load_scenario("half-doublet"), faults=tuple(faults))
    bus = ListBus()
    s = FaultyCanSender(bus, FaultBoard("imu_can", sc), rng_for(sc, "imu_can", "can_link"))
    t0 = sc.time.start_gps.seconds
    sent = []
    for k in range(n_samples):
        t = k / 200.0
        for m in encode_sample(ImuWireSample(t0 + t, (0.1, -0.2, -9.8), (0.01, 0.0, -0.01),
                                             0.0, 0.0, 1.0), k):
            s.send(m, t)
            sent.append(m)
    s.flush()
    return sent, bus.frames, s.stats


def test_given_can_duplication_when_frames_are_sent_then_each_copy_follows_its_frame():
    # GIVEN duplication with probability 0.25 on can_bus from 0.5 s for 1 s; WHEN 2 s of IMU
    # frames go through the shim; THEN the bus sees every frame once, in order, plus copies each
    # right behind its original, only inside the window, about 25 % of its frames (binomial,
    # 4 sigma), and none of the draws outside it (the clean part bit-identical)
    sent, got, st = _can_run([Fault("can_bus", "duplication", 0.5, 1.0, {"probability": 0.25})])
    t_of = {id(m): k // 7 / 200.0 for k, m in enumerate(sent)}  # 7 frames a sample, 200 Hz
    originals, copies = [], 0
    for j, m in enumerate(got):
        if j > 0 and m is got[j - 1]:
            copies += 1
            assert 0.5 <= t_of[id(m)] < 1.5
            continue
        originals.append(m)
    assert [id(m) for m in originals] == [id(m) for m in sent] and copies == st["duplicated"]
    n_window = 200 * 7  # 1 s of 200 Hz samples, 7 frames each
    assert abs(copies - 0.25 * n_window) <= 4 * math.sqrt(n_window * 0.25 * 0.75)
    _, clean, _ = _can_run([])

    def key(m):
        return m.arbitration_id, bytes(m.data), m.timestamp

    assert [key(m) for m in clean] == [key(m) for m in sent]


def test_given_zenoh_duplication_when_published_then_frames_twice_in_the_window_only():
    # GIVEN duplication with probability 1 on the rover's wire from t = 3 s for 2 s; WHEN two
    # frames an epoch are published for 8 s; THEN epochs 3 and 4 arrive twice, frame by frame
    # (each copy right behind its original), every other epoch once
    sc = replace(load_scenario("half-doublet"),
                 faults=(Fault("gps_receiver", "duplication", 3.0, 2.0, {"probability": 1.0}),))
    pub = ListPub()
    fp = FaultyPublisher(pub, FaultBoard("gps_receiver", sc), rng_for(1, "gps_receiver", "ubx"),
                         targets=("gps_receiver",))
    want = []
    for t in range(8):
        for j in range(2):
            f = _ubx_frame(10 * t + j)
            fp.put(f, float(t))
            want += [f, f] if 3 <= t < 5 else [f]
    fp.flush()
    assert pub.sent == want and fp.stats["duplicated"] == 4


def test_given_duplicated_wires_when_the_ekf_runs_then_its_output_is_the_clean_runs(tmp_path):
    # GIVEN 12 s of wires of which every rover, station and CAN frame between 4 s and 8 s comes
    # twice; WHEN the EKF runs on them and on the clean wires; THEN the nav CSV is byte-identical
    # (a rover epoch again is not fused again: rover_epochs_duplicate counts the 4; the station's
    # corrections are the same numbers again; the IMU decoder drops a frame it has)
    sc = scenario()
    sim = WireSim(sc)
    clean = sim.wires(12.0)
    dup = []
    for e in clean:
        dup.append(e)
        if 4.0 <= e[0] - sim.t0 < 8.0:
            dup.append(e)
    outs = [(nc.files.nav_path.read_bytes(), nc.report())
            for nc in (run_nav(sc, ev, tmp_path / name) for name, ev in
                       (("clean", clean), ("dup", dup)))]
    assert outs[0][0].count(b"\n") > 100 and outs[0][0] == outs[1][0]
    fusion = outs[1][1]["fusions"]
    assert fusion["rover_epochs_duplicate"] == 4 and fusion["rover_epochs"] == \
        outs[0][1]["fusions"]["rover_epochs"]
    assert outs[1][1]["wires"]["can"]["rejected_by_reason"]["duplicate"] == 4 * 200 * 7
