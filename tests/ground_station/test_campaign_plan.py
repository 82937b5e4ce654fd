"""Campaign plans (``archytas.app.campaign_plan``) and refusals before anything is submitted; no
processes, no cluster."""

from __future__ import annotations

import tomllib

import pytest

from archytas.app import campaign, campaign_plan
from archytas.app.campaign_plan import build_plan, sweep_from_args
from archytas.scenario import ConfigError, parse_scenario

RAMP = ('[{target = "gps_receiver", type = "sat_clock_ramp", start_s = 2.0, duration_s = 5.0, '
        'params = {prn = 5, rate_mps = 1.0}}]')


def _cell_scenario(cell):
    return parse_scenario(tomllib.loads(cell.scenario_toml))


def test_grid_cells_times_seeds_and_values_reach_the_scenario():
    sw = sweep_from_args([f"faults={RAMP}", "duration_s=8"],
                         ["faults.0.params.rate_mps=0.1,0.5", "gnss.correction_latency_s=0,2"],
                         [], None, None)
    plan = build_plan("half-doublet", 3, {"seed": 10}, sw)
    assert plan.seeds == (10, 11, 12)
    assert len(plan.cells) == 4 and len(plan.tasks) == 12
    got = {(c.params["faults.0.params.rate_mps"], c.params["gnss.correction_latency_s"])
           for c in plan.cells}
    assert got == {(0.1, 0), (0.1, 2), (0.5, 0), (0.5, 2)}
    for c in plan.cells:
        sc = _cell_scenario(c)
        assert sc.duration_s == 8.0 and sc.mode == "fast"
        assert sc.faults[0].params["rate_mps"] == c.params["faults.0.params.rate_mps"]
        assert sc.gnss.correction_latency_s == c.params["gnss.correction_latency_s"]
    assert len({t.run_name for t in plan.tasks}) == 12  # one run folder per cell and seed


def test_mode_fast_by_default_and_realtime_when_the_campaign_sets_it():
    """GIVEN a campaign of a scenario, WHEN it says nothing of the mode THEN its runs are fast
    (lockstep); WHEN it sets ``mode=realtime`` (or sweeps it) THEN the cell's scenario and what
    the worker hands the launcher say realtime (it was silently fast before: session 9)."""
    from archytas.app.campaign_worker import _cell_mode

    plan = build_plan("half-doublet", 1, {}, sweep_from_args([], [], [], None, None))
    assert [_cell_scenario(c).mode for c in plan.cells] == ["fast"]
    assert _cell_mode(plan.tasks[0]) == "fast"
    plan = build_plan("half-doublet", 2, {}, sweep_from_args(["mode=realtime"], [], [], None,
                                                             None))
    assert [_cell_scenario(c).mode for c in plan.cells] == ["realtime"]
    assert {_cell_mode(t) for t in plan.tasks} == {"realtime"}
    plan = build_plan("half-doublet", 1, {}, sweep_from_args([], ["mode=fast,realtime"], [],
                                                             None, None))
    assert sorted(_cell_mode(t) for t in plan.tasks) == ["fast", "realtime"]


def test_random_sample_is_seeded_and_within_its_range():
    sw = {"set": {"faults": tomllib.loads(f"v = {RAMP}")["v"]},
          "random": {"faults.0.start_s": {"uniform": [1.0, 3.0]},
                     "imu.grade": {"choice": ["tactical", "industrial"]}},
          "samples": 6, "sample_seed": 4}
    a = build_plan("half-doublet", 1, None, sw)
    b = build_plan("half-doublet", 1, None, sw)
    assert [c.params for c in a.cells] == [c.params for c in b.cells]  # reproducible from seed
    assert a.fingerprint == b.fingerprint
    starts = [c.params["faults.0.start_s"] for c in a.cells]
    assert len(set(starts)) == 6 and all(1.0 <= s <= 3.0 for s in starts)
    c = build_plan("half-doublet", 1, None, {**sw, "sample_seed": 5})
    assert [x.params for x in c.cells] != [x.params for x in a.cells]


@pytest.mark.parametrize(("sweep", "needle"), [
    ({"grid": {"gnss.profile": ["modern", "nope"]}}, "gnss.profile"),       # bad value
    ({"grid": {"gnss.profiel": ["modern"]}}, "unknown key"),                 # misspelt key
    ({"grid": {"faults.0.params.rate_mps": [0.1]}}, "faults.0"),             # no such fault
    ({"grid": {"duration_s": []}}, "non-empty"),                             # empty grid
    ({"grid": {"duration_s": [5, 5]}}, "repeated"),
    ({"grid": {"duration_s": [-1]}}, "duration_s"),
    ({"set": {"faults": tomllib.loads(f"v = {RAMP}")["v"]},
      "grid": {"faults.0.params.rate_mps": ["fast"]}}, "rate_mps"),          # fault param type
    ({"random": {"duration_s": {"normal": [1, 2]}}, "samples": 2}, "unknown distribution"),
    ({"random": {"duration_s": {"uniform": [5, 2]}}, "samples": 2}, "HI"),
    ({"samples": 3}, "without any random key"),
    ({"grdi": {}}, "unknown key"),
])
def test_bad_grid_refused_before_anything_is_submitted(monkeypatch, tmp_path, sweep, needle):
    started = []
    monkeypatch.setattr(campaign, "open_client", lambda *a, **k: started.append(a))
    with pytest.raises(ConfigError, match=needle):
        campaign.run_campaign("half-doublet", 2, tmp_path / "c", sweep=sweep, progress=False)
    assert started == [] and not (tmp_path / "c").exists()


def test_bad_scenario_seed_scheduler_refused(monkeypatch, tmp_path):
    monkeypatch.setattr(campaign, "open_client", lambda *a, **k: pytest.fail("cluster started"))
    with pytest.raises(ConfigError, match="not found"):
        campaign.run_campaign("no-such-scenario", 2, tmp_path / "c", progress=False)
    with pytest.raises(ConfigError, match="runs"):
        campaign.run_campaign("half-doublet", 0, tmp_path / "c", progress=False)
    with pytest.raises(ConfigError, match="tcp://HOST:PORT"):
        campaign.run_campaign("half-doublet", 2, tmp_path / "c", scheduler="10.0.0.1:8786",
                              progress=False)
    assert not (tmp_path / "c").exists()


def test_cli_refuses_a_bad_sweep_with_exit_2(capsys):
    from archytas.app import cli

    assert cli.main(["campaign", "half-doublet", "--runs", "2", "--sweep", "nav.estimatr=ekf"]) \
        == 2
    assert "nav.estimatr" in capsys.readouterr().err


def test_cli_refuses_an_unknown_url_scheme_before_anything_runs(monkeypatch, capsys):
    from archytas.app import cli

    monkeypatch.setattr(campaign, "open_client", lambda *a, **k: pytest.fail("cluster started"))
    assert cli.main(["campaign", "half-doublet", "--runs", "1", "--out", "nosuch://x/y"]) == 2
    assert "--out nosuch://x/y: Protocol not known: nosuch" in capsys.readouterr().err


def test_values_parse_as_toml():
    assert campaign_plan.parse_values("0.1,0.5", "k") == [0.1, 0.5]
    assert campaign_plan.parse_values('"a",[1, 2]', "k") == ["a", [1, 2]]
    assert campaign_plan.parse_values("tactical,industrial", "k") == ["tactical", "industrial"]
    assert campaign_plan.parse_value("[]", "k") == []
