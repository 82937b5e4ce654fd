"""Fusion time horizon: release in measurement-time order at newest IMU - delay, whatever the
arrival order; late items counted and dropped; split steps for epochs between IMU samples; the
output predictor.  Reference: the ordering rule of nav_computer/horizon.py; kinematics for the
predictor (constant acceleration: p = p0 + v0 t + a t^2 / 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archytas.contracts import imu_can
from nav_computer.core import NavComputer
from nav_computer.horizon import FusionHorizon, OutputPredictor
from nav_computer.output import TangentPlane
from nav_computer.types import ImuSample, NavSolution
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario


def _imu(t, dt=0.005, f=(0.0, 0.0, -9.8), w=(0.0, 0.0, 0.0)):
    return ImuSample(t, dt, np.array(f, float), np.array(w, float), 0.0, 0.0, 0.0)


def test_release_order_is_measurement_order_for_any_arrival_order():
    # GIVEN IMU samples at 200 Hz and GNSS items in between, pushed in a shuffled order
    rng = np.random.default_rng(1994)
    items = [("imu", 100.0 + k * 0.005) for k in range(1, 201)]
    items += [("rover", 100.25), ("base", 100.25), ("rover", 100.5), ("base", 100.7003)]
    released = []
    for trial in range(3):
        h = FusionHorizon(delay_s=0.2)
        order = sorted(items, key=lambda it: it[1])  # emission order
        if trial:
            # delay GNSS items by less than the horizon (what transport jitter can do); the IMU
            # stream keeps its own order (one ordered wire)
            order.sort(key=lambda it: it[1] + (rng.uniform(0.0, 0.15) if it[0] != "imu" else 0))
        out = []
        for wire, t in order:
            assert h.push(wire, t, (wire, t))
            if wire == "imu":
                out += [x.payload for x in h.pop_ready()]
        out += [x.payload for x in h.pop_ready(drain=True)]
        released.append(out)
    # THEN every trial releases the same sequence, sorted by (time, imu < base < rover)
    assert released[0] == released[1] == released[2]
    rank = {"imu": 0, "base": 1, "rover": 2}
    keys = [(round(t * 1e6), rank[w]) for w, t in released[0]]
    assert keys == sorted(keys)
    assert len(released[0]) == len(items)


def test_look_ahead_is_the_next_item_however_the_release_is_batched():
    # GIVEN IMU samples at 200 Hz and a rover epoch 234 us after one of them (a receiver clock
    # offset), released once an IMU push at a time and once in large batches (a lockstep ack
    # raising through_s releases many samples at once; the drain releases the rest)
    def run(batched: bool) -> list[tuple[float, float | None]]:
        h = FusionHorizon(delay_s=0.2)
        if batched:
            h.through_s = 99.0  # nothing released until the cap moves
        seen = []
        h.push("rover", 100.500234, "rover")
        for k in range(1, 201):
            h.push("imu", 100.0 + k * 0.005, "imu")
            if batched and k % 50 == 0:
                h.through_s = 100.0 + k * 0.005
            for x in h.iter_ready():
                nxt = h.peek("imu")
                seen.append((x.t_s, None if nxt is None else nxt.t_s))
        for x in h.iter_ready(drain=True):
            nxt = h.peek("imu")
            seen.append((x.t_s, None if nxt is None else nxt.t_s))
        return seen

    one, batched = run(False), run(True)
    # THEN what each item sees next is the same, and it is the IMU sample that follows it (the
    # sample whose rates a split step at the rover epoch uses: 100.505 s, not 100.510 s)
    assert one == batched
    assert dict(one)[100.500234] == pytest.approx(100.505)
    assert all(n is None or n > t for t, n in one)


def test_lockstep_lateness_is_judged_on_the_senders_clock_not_on_this_process_progress():
    # GIVEN lockstep: the sources have acked 100.6 s (through_s), and a rover epoch of 100.3 s
    # that its source sent after its ack of 100.6 s (a link delayed 0.3 s), while this process
    # has got to the IMU sample of 100.2 s (lagging) or of 100.7 s (ahead); horizon 0.2 s
    def judge(newest_imu_s: float) -> tuple[bool, int]:
        h = FusionHorizon(delay_s=0.2)
        h.through_s = 100.6
        k = 0
        while 100.0 + (k + 1) * 0.005 <= newest_imu_s + 1e-9:
            k += 1
            h.push("imu", 100.0 + k * 0.005, None)
            list(h.iter_ready())
        ok = h.push("rover", 100.3, "late link", sent_after_s=100.6)
        on_time = h.push("rover", 100.45, "on time", sent_after_s=100.6)
        return ok, int(on_time), h.late["rover"]

    # THEN the same verdict both ways (the rule: late iff t < sent_after_s - delay_s = 100.4 s):
    # the delayed epoch is late, the one 0.15 s behind its sender's clock is not
    assert judge(100.2) == judge(100.7) == (False, 1, 1)


def test_lockstep_release_stops_strictly_below_through_minus_delay():
    # GIVEN sources acked through 100.5 s and IMU samples far beyond it
    h = FusionHorizon(delay_s=0.2)
    h.through_s = 100.5
    for k in range(1, 201):
        h.push("imu", 100.0 + k * 0.005, None)
    out = [x.t_s for x in h.iter_ready()]
    # THEN nothing at or after through - delay (100.3 s) is released: an item that its source
    # may still send on time (t >= 100.3 s) is never passed
    assert out and max(out) < 100.3 and max(out) == pytest.approx(100.295)


def test_late_item_is_counted_and_dropped():
    # GIVEN a horizon that has released up to 100.3 s
    h = FusionHorizon(delay_s=0.2)
    for k in range(1, 101):
        h.push("imu", 100.0 + k * 0.005, None)
        h.pop_ready()
    assert h.horizon_s == pytest.approx(100.3)
    # WHEN a rover epoch of 100.1 s arrives now
    ok = h.push("rover", 100.1, "late")
    # THEN it is refused and counted, never released
    assert not ok and h.late["rover"] == 1
    assert all(x.payload != "late" for x in h.pop_ready(drain=True))


def _run(events, sc):
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    return fe, pl


def test_node_output_is_identical_for_shuffled_arrivals(tmp_path):
    # GIVEN 4 s of wires, delivered once in emission order and once with every GNSS frame delayed
    # by up to 150 ms of sim time (less than the 200 ms horizon) and the wires interleaved anew
    sc = scenario()
    sim = WireSim(sc)
    ev = sim.wires(4.0)
    rng = np.random.default_rng(sc.seed)
    jittered = sorted(
        enumerate(ev),
        key=lambda ie: (ie[1][0] + (rng.uniform(0.0, 0.15) if ie[1][1] != "can" else 0.0), ie[0]))
    outs = []
    for name, order in (("ordered", ev), ("shuffled", [e for _, e in jittered])):
        fe, pl = _run(order, sc)
        nc = NavComputer(sc, "fake", tmp_path / name, estimator=fe)
        # WHEN each is fed to a nav computer
        feed(nc, order)
        nc.finish()
        nc.close()
        outs.append((nc.files.nav_path.read_bytes(), nc.files.innov_path.read_bytes(),
                     fe.predicts, nc.horizon.late.copy()))
    # THEN the CSVs are byte-identical, the estimator saw the same predictions, nothing was late
    assert outs[0][0] == outs[1][0] and outs[0][1] == outs[1][1]
    assert outs[0][2] == outs[1][2]
    assert sum(outs[1][3].values()) == 0
    assert outs[0][0].count(b"\n") > 100  # rows were written (50 Hz after the first fix)


def test_node_output_is_identical_however_the_lockstep_batches_the_release(tmp_path):
    # GIVEN 6 s of wires, rover epochs 2 ms after an IMU sample (a split step, which looks ahead
    # at the next IMU sample), fed to the EKF once as replay feeds them (a release at every IMU
    # sample) and once as the lockstep node does: nothing released until the sources' acks move
    # through_s, here in coarse 0.3 s steps 0.5 s behind the IMU, so each ack releases a batch of
    # ~60 samples, cut at the ack's time
    sc = scenario()
    sim = WireSim(sc)
    ev = [(sim.t0, "rtcm", sim.station_frame())]
    ev += [(sim.t0, "rtcm", f) for f in sim.ephemeris_frames(sim.t0)]
    rng = np.random.default_rng(7)
    for k in range(1200):
        t = sim.t0 + 0.002 + k * 0.005
        # the WireSim level flight with seeded vibration (0.3 m/s^2, 2 mrad/s 1-sigma), so that
        # one IMU sample's rates differ from the next's
        a, w = rng.normal(0.0, 0.3, 3), rng.normal(0.0, 2e-3, 3)
        sample = imu_can.ImuWireSample(
            sample_time_s=t, accel_body_mps2=(a[0], a[1], a[2] - 9.80665),
            gyro_body_radps=tuple(w), incl_roll_rad=0.0, incl_pitch_rad=0.0,
            heading_rad=math.pi / 2, rate_hz=200, grade="tactical")
        ev += [(t, "can", m) for m in imu_can.encode_sample(sample, k + 1)]
        if k % 200 == 199:  # the whole second 2 ms before the next sample
            ev += [(t - 0.002, "rtcm", sim.base_obs_frame(t - 0.002)),
                   (t - 0.002, "ubx", sim.rawx_frame(t - 0.002))]
    ev.sort(key=lambda e: e[0])
    outs = []
    for name in ("replay", "lockstep"):
        nc = NavComputer(sc, "ekf", tmp_path / name)
        if name == "lockstep":
            nc.horizon.through_s = sim.t0 - 1.0
        next_ack = sim.t0 + 0.3
        for t, wire, payload in ev:
            if name == "lockstep" and t >= next_ack + 0.5:  # acks 0.5 s behind the IMU
                nc.set_sources_through(next_ack)
                next_ack += 0.3
            feed(nc, [(t, wire, payload)])
        nc.finish()
        nc.close()
        outs.append((nc.files.nav_path.read_bytes(), nc.files.innov_path.read_bytes()))
    # THEN the nav and innovation CSVs are byte-identical (horizon rules 6-7)
    assert outs[0][0].count(b"\n") > 100 and outs[0][1].count(b"\n") > 10
    assert outs[0] == outs[1]


def test_epoch_between_imu_samples_splits_the_prediction(tmp_path):
    # GIVEN IMU samples at 200 Hz offset by 2 ms from the whole GNSS second
    sc = scenario()
    sim = WireSim(sc)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    nc = NavComputer(sc, "fake", tmp_path, estimator=fe)
    for f in [sim.station_frame()] + sim.ephemeris_frames(sim.t0):
        nc.on_rtcm(f)
    nc.on_rtcm(sim.base_obs_frame(sim.t0 + 1.0))
    nc.on_ubx(sim.rawx_frame(sim.t0 + 1.0))
    for k in range(260):
        for m in sim.imu_frames(sim.t0 + 0.002 + k * 0.005):
            nc.on_can(m)
    nc.finish()
    # WHEN the epoch at t0 + 1 s is fused
    # THEN the estimator was predicted exactly to the epoch time, then on to the next sample,
    # with intervals that add up (no time lost or counted twice)
    times = [t for t, _ in fe.predicts]
    assert any(abs(t - (sim.t0 + 1.0)) < 1e-9 for t in times)
    assert fe.epochs and fe.epochs[0].t_s == pytest.approx(sim.t0 + 1.0, abs=1e-9)
    dts = [dt for _, dt in fe.predicts[1:]]
    assert sum(dts) == pytest.approx(times[-1] - times[0], abs=1e-9)
    assert nc.fusion["imu_split_steps"] == 1


def test_output_predictor_extrapolates_constant_acceleration():
    # GIVEN level attitude (yaw 0 = north), specific force giving 1 m/s^2 north and gravity 9.8
    g = np.array([0.0, 0.0, -9.8])
    pred = OutputPredictor(g)
    # FRD body with yaw 0: x = north; f_body = (1, 0, -9.8) -> a_enu = (0, 1, 0)
    samples = [_imu(10.0 + k * 0.005, f=(1.0, 0.0, -9.8)) for k in range(41)]
    for s in samples[:1]:
        pred.on_newest_imu(s)
    p0, v0 = np.array([5.0, 7.0, 100.0]), np.array([0.0, 30.0, 0.0])
    sol = NavSolution(samples[0].t_s, np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, np.eye(3), np.eye(3))
    pred.on_horizon(samples[0].t_s, sol, p0, v0)
    for s in samples[1:]:
        pred.on_newest_imu(s)
    # WHEN the output is read 0.2 s after the horizon
    out = pred.output()
    tau = 0.2
    # THEN it is the kinematic extrapolation (exact for piecewise-constant input, to 1e-9 m)
    np.testing.assert_allclose(out.vel_enu_mps, v0 + np.array([0, 1.0, 0]) * tau, atol=1e-9)
    np.testing.assert_allclose(out.pos_enu_m, p0 + v0 * tau + 0.5 * np.array([0, 1.0, 0]) * tau**2,
                               atol=1e-9)
    assert out.t_s == pytest.approx(10.2)
    assert out.yaw_rad == pytest.approx(0.0, abs=1e-12) or out.yaw_rad == pytest.approx(2 * math.pi)


def test_output_predictor_uses_the_estimator_attitude():
    # GIVEN a raw integration started at yaw 0 while the estimator says yaw 90 deg (east)
    g = np.array([0.0, 0.0, -9.8])
    pred = OutputPredictor(g)
    samples = [_imu(10.0 + k * 0.005, f=(2.0, 0.0, -9.8)) for k in range(21)]
    pred.on_newest_imu(samples[0])
    sol = NavSolution(samples[0].t_s, np.zeros(3), np.zeros(3), 0.0, 0.0, math.pi / 2, np.eye(3),
                      np.eye(3))
    pred.on_horizon(samples[0].t_s, sol, np.zeros(3), np.zeros(3))
    for s in samples[1:]:
        pred.on_newest_imu(s)
    out = pred.output()
    # THEN the forward acceleration goes east (2 m/s^2 for 0.1 s -> 0.2 m/s east) and yaw is 90 deg
    np.testing.assert_allclose(out.vel_enu_mps, [0.2, 0.0, 0.0], atol=1e-9)
    assert out.yaw_rad == pytest.approx(math.pi / 2, abs=1e-12)
