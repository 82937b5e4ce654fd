"""The ``reordering`` fault on the Zenoh GNSS wires (rover UBX, station RTCM 3): a frame held
until the next ``depth`` frames of its publisher have gone out, and the nav computer never fusing
an epoch out of time order.

References: the fault's definition (contracts.faults: the CAN shim's semantics, FaultyCanSender);
the nav computer's own run on the same wires in order (its epoch counts and its solution)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from archytas.app.launcher import run
from archytas.faults import FaultBoard, rng_for
from archytas.faults.zenoh_link import FaultyPublisher
from archytas.scenario import Fault, load_scenario
from ground_station import runio
from tests.faults.test_links_and_effects import ListPub, _ubx_frame
from tests.helpers.bench_faults import _errors, _scenario
from tests.helpers.nav_wiresim import WireSim, run_nav, scenario


def _rover_publishes(fault: Fault, n: int):
    """The rover's link shim under ``fault``, one UBX frame a second for n s: (frames, the
    publisher that received them, the shim, frames it still held before the final flush)."""
    sc = replace(load_scenario("half-doublet"), faults=(fault,))
    pub = ListPub()
    fp = FaultyPublisher(pub, FaultBoard("gps_receiver", sc), rng_for(1, "gps_receiver", "ubx"),
                         targets=("gps_receiver",))
    frames = [_ubx_frame(k) for k in range(n)]
    for k, f in enumerate(frames):
        fp.put(f, float(k))
    held = fp.held
    fp.flush()
    return frames, pub, fp, held


def test_given_reordering_when_published_then_each_held_frame_follows_the_next_depth():
    # GIVEN reordering with probability 1 and depth 2 on the rover's wire from t = 2 s for 3 s
    fault = Fault("gps_receiver", "reordering", 2.0, 3.0, {"probability": 1.0, "depth": 2})
    # WHEN one frame a second is published for 8 s
    frames, pub, fp, held_at_end = _rover_publishes(fault, 8)
    # THEN the frames of 2, 3 and 4 s are held (none of them overtakes another) and go out once
    # two later frames have (5 and 6 s), in their own order; nothing lost, nothing doubled
    assert pub.sent == [frames[i] for i in (0, 1, 5, 6, 2, 3, 4, 7)]
    assert fp.stats["reordered"] == 3 and fp.stats["sent"] == 8 and held_at_end == 0


def test_given_reordering_outside_its_window_or_on_another_target_then_nothing_moves():
    # GIVEN the same fault on the station's link; WHEN the rover publishes; THEN in order
    fault = Fault("dgps_link", "reordering", 0.0, 10.0, {"probability": 1.0, "depth": 3})
    frames, pub, fp, _ = _rover_publishes(fault, 5)
    assert pub.sent == frames and fp.stats["reordered"] == 0


def _reordered(sim: WireSim, events, sc):
    """The events with the rover's and the station's frames passed through their link shims
    (each released frame placed where the put that released it happened)."""
    shims = {}
    for wire, node, targets in (("ubx", "gps_receiver", ("gps_receiver",)),
                                ("rtcm", "reference_station", ("reference_station",
                                                               "dgps_link"))):
        pub = ListPub()
        shims[wire] = (pub, FaultyPublisher(pub, FaultBoard(node, sc), rng_for(sc, node, "link"),
                                            targets=targets))
    out = []
    for t, wire, payload in events:
        if wire not in shims:
            out.append((t, wire, payload))
            continue
        pub, fp = shims[wire]
        n = len(pub.sent)
        fp.put(payload, t - sim.t0)
        out += [(t, wire, p) for p in pub.sent[n:]]
    for wire, (pub, fp) in shims.items():
        n = len(pub.sent)
        fp.flush()
        out += [(events[-1][0], wire, p) for p in pub.sent[n:]]
    return out, {w: fp.stats for w, (_, fp) in shims.items()}


def test_given_reordered_gnss_wires_when_the_ekf_runs_then_no_epoch_is_fused_out_of_order(
        tmp_path):
    # GIVEN 14 s of wires whose rover epochs and station corrections are reordered (probability
    # 0.5, depth 1: an epoch arrives after the next one) from 4 s to 10 s
    sc = replace(scenario(), faults=(
        Fault("gps_receiver", "reordering", 4.0, 6.0, {"probability": 0.5, "depth": 1}),
        Fault("dgps_link", "reordering", 4.0, 6.0, {"probability": 0.5, "depth": 1})))
    sim = WireSim(sc)
    clean = sim.wires(14.0)
    moved, stats = _reordered(sim, clean, sc)
    assert stats["ubx"]["reordered"] >= 1 and stats["rtcm"]["reordered"] >= 1
    def frames(evs):
        return sorted(repr(p) for _, w, p in evs if w != "can")

    assert frames(moved) == frames(clean)  # the same frames, moved only
    # WHEN the EKF runs on them and on the wires in order
    ref = run_nav(scenario(), clean, tmp_path / "clean")
    nc = run_nav(sc, moved, tmp_path / "moved")
    rep, rep0 = nc.report(), ref.report()
    f, f0 = rep["fusions"], rep0["fusions"]
    # THEN each rover epoch that arrived after the next one (1 s late, beyond the fusion
    # horizon's 0.2 s) is dropped as late, never fused out of order: the fused count is the
    # clean run's minus the reordered ones; each station epoch that arrived late is still applied
    # (the corrections are a table; it is newer than the table's when it lands, just before the
    # next one is released) so every station epoch is used
    assert rep["horizon"]["late"]["rover"] == stats["ubx"]["reordered"]
    assert f["rover_epochs"] == f0["rover_epochs"] - stats["ubx"]["reordered"]
    assert f["base_items_late_applied"] == stats["rtcm"]["reordered"]
    assert f["base_epochs"] == f0["base_epochs"]
    # AND the solution stays within 3 sigma of the in-order run's everywhere (a lost epoch or a
    # correction one epoch older moves it by less than its own uncertainty)
    a = runio.read_csv_columns(nc.files.nav_path)
    b = runio.read_csv_columns(ref.files.nav_path)
    n = min(len(a["gps_s"]), len(b["gps_s"]))
    assert n > 400 and np.array_equal(a["gps_s"][:n], b["gps_s"][:n])
    d = np.column_stack([a[k][:n] - b[k][:n] for k in ("e_m", "n_m", "u_m")])
    sig = np.column_stack([a[k][:n] for k in ("sig_e_m", "sig_n_m", "sig_u_m")])
    live = np.isfinite(d).all(axis=1) & np.isfinite(sig).all(axis=1)
    assert live.sum() > 400 and (np.abs(d[live]) <= 3.0 * sig[live]).all()


@pytest.mark.integration
@pytest.mark.bench
def test_bench_reordered_rover_wire_no_epoch_fused_out_of_order(tmp_path):
    # GIVEN the approach (40 s) whose rover wire reorders 30 % of its frames, each held behind
    # the next six (more than one epoch's messages: RAWX, CLOCK, SAT, PVT), from 15 s for 15 s
    scen = _scenario(tmp_path, "reorder", 40.0,
                     [Fault("gps_receiver", "reordering", 15.0, 15.0,
                            {"probability": 0.3, "depth": 6})])
    run_dir = tmp_path / "run"
    # WHEN the whole bench runs
    run(str(scen), run_dir, progress=False, evaluate=False)
    rover = json.loads((run_dir / "reports" / "gps_receiver.json").read_text())
    nav = json.loads((run_dir / "reports" / "nav_computer.json").read_text())
    # THEN the shim reordered frames, every rover epoch the nav computer did not fuse arrived
    # behind its horizon (counted late), none was fused out of order or twice
    late = nav["horizon"]["late"].get("rover", 0)
    missing = rover["epochs"] - nav["fusions"]["rover_epochs"]
    assert rover["link"]["reordered"] >= 5
    assert 1 <= missing <= late, (missing, late)
    # AND the solution stays inside its 3-sigma horizontal radius (+ 1 m) through the fault
    t, err, s3, _ = _errors(run_dir)
    w = (t >= 15.0) & (t < 35.0)
    assert w.sum() > 100 and np.all(err[w] <= s3[w] + 1.0)
