"""Replay: the nav computer alone on a run folder's recorded wires gives byte-identical CSVs run
after run, and the same bytes as a live-like feed of the same wires with transport jitter (the
live node's situation).  Reference: the ordering rule of nav_computer/horizon.py."""

from __future__ import annotations

import numpy as np
import pytest

from nav_computer.core import NavComputer
from nav_computer.replay import main as replay_main
from nav_computer.replay import replay_run
from tests.helpers.nav_wiresim import WireSim, feed, scenario
from tests.helpers.nav_wiresim import record_run_folder as _record


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sc = scenario()
    sim = WireSim(sc)
    ev = sim.wires(8.0)
    run = tmp_path_factory.mktemp("run")
    _record(run, ev, sc)
    return run, ev, sc


@pytest.mark.parametrize("estimator", ["ekf", "complementary"])
def test_replay_twice_is_byte_identical(recorded, tmp_path, estimator):
    run, _, _ = recorded
    # WHEN the same run folder is replayed twice
    a = replay_run(run, estimator, tmp_path / "a")
    b = replay_run(run, estimator, tmp_path / "b")
    # THEN both CSVs are byte-identical and not trivial
    assert a.name == f"nav_{estimator}.csv"
    assert a.read_bytes() == b.read_bytes()
    ia = a.with_name(f"innovations_{estimator}.csv")
    assert ia.read_bytes() == b.with_name(ia.name).read_bytes()
    assert a.read_text().count("\n") > 200
    assert (tmp_path / "a" / "reports" / f"nav_replay_{estimator}.json").exists()


def test_replay_equals_a_live_feed_with_jitter(recorded, tmp_path):
    run, ev, sc = recorded
    # GIVEN the live situation: the same frames, GNSS frames arriving up to 150 ms of sim time
    # late relative to the CAN frames (less than the 200 ms fusion horizon)
    rng = np.random.default_rng(sc.seed)
    order = [e for _, e in sorted(
        enumerate(ev),
        key=lambda ie: (ie[1][0] + (rng.uniform(0, 0.15) if ie[1][1] != "can" else 0.0), ie[0]))]
    live = NavComputer(sc, "ekf", tmp_path / "live")
    feed(live, order)
    live.finish()
    live.close()
    # WHEN the recorded run folder is replayed
    rep = replay_run(run, "ekf", tmp_path / "replay")
    # THEN the outputs are byte-identical, and the live report says so (nothing late)
    assert live.files.nav_path.read_bytes() == rep.read_bytes()
    assert live.report()["reproducible_by_replay"] is True


def test_replay_command_line(recorded, tmp_path, capsys):
    run, _, _ = recorded
    assert replay_main([str(run), "--estimator", "ekf", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "nav_ekf.csv").exists()
    assert capsys.readouterr().out.strip().endswith("nav_ekf.csv")
    assert replay_main([str(tmp_path / "nothing"), "--estimator", "ekf"]) == 2


def test_replay_with_configuration_overrides_and_tag(recorded, tmp_path):
    run, _, _ = recorded
    # WHEN the complementary filter is replayed without accelerometers under its own tag
    path = replay_run(
        run,
        "complementary",
        tmp_path,
        config_overrides={"use_accelerometers": False},
        tag="complementary-noaccel",
    )
    base = replay_run(run, "complementary", tmp_path)
    # THEN the outputs carry the tag, the report says what was overridden, and the run differs
    assert path.name == "nav_complementary-noaccel.csv"
    assert (tmp_path / "innovations_complementary-noaccel.csv").exists()
    import json

    rep = json.loads((tmp_path / "reports" / "nav_replay_complementary-noaccel.json").read_text())
    assert rep["config_overrides"] == {"use_accelerometers": False}
    assert rep["estimator_config"]["use_accelerometers"] is False and rep["tag"] == path.stem[4:]
    assert base.name == "nav_complementary.csv" and base.read_bytes() != path.read_bytes()
    assert "no_accelerometers" in path.read_text().splitlines()[-1]
    # the same from the command line, byte for byte
    out = tmp_path / "cli"
    assert replay_main([str(run), "--estimator", "complementary", "--out", str(out),
                        "--set", "use_accelerometers=false", "--tag", "complementary-noaccel"]) == 0
    assert (out / path.name).read_bytes() == path.read_bytes()
    # unknown fields and bad values are refused before anything runs
    assert replay_main([str(run), "--estimator", "ekf", "--set", "no_such_field=1"]) == 2
    assert replay_main([str(run), "--estimator", "ekf", "--set", "use_accelerometers=maybe"]) == 2
