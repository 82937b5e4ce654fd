"""Campaign aggregation with the launcher replaced by synthetic run folders (no processes):
seeds, isolation of a failed run, pooled statistics, Monte Carlo NEES against chi-square bounds."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from scipy import stats

from archytas.app import campaign, launcher
from ground_station.evaluate import evaluate_run


def _fake_launcher(make_run, sigma_scale, calls):
    def run(scenario, out_dir=None, overrides=None, **kw):
        kw = {**kw, "_t0": time.monotonic()}
        calls.append((scenario, overrides["seed"], kw))
        try:
            if overrides["seed"] == 1994 + 3:
                raise RuntimeError("node gps_receiver died")
            r = make_run(out_dir.parent, run_name=out_dir.name, seed=overrides["seed"],
                         bias_enu_m=(0.0, 0.0, 0.0), nav_rate_hz=10.0, sigma_scale=sigma_scale,
                         duration_s=30.0)
            return {"navigation": evaluate_run(r.run_dir)["estimators"],
                    "seed": overrides["seed"]}
        finally:
            kw["_t1"] = time.monotonic()

    return run


def test_campaign_aggregates_and_survives_a_failed_run(tmp_path, monkeypatch, make_run_at):
    calls = []
    monkeypatch.setattr(launcher, "run", _fake_launcher(make_run_at, 1.0, calls))
    out = tmp_path / "camp"
    # threads in this process (processes=False), so the replaced launcher is the one called
    c = campaign.run_campaign("half-doublet", 6, out, jobs=2, overrides={"duration_s": 20},
                              progress=False, retries=0, processes=False)
    assert sorted(s for _, s, _ in calls) == list(range(1994, 2000))  # scenario seed + i
    assert all(kw["dashboard_port"] == 0 and kw["progress"] is False for _, _, kw in calls)
    # every run isolated: runs that overlap in time share no port (a port leased by a finished
    # run may be leased again)
    def ports(kw):
        return {kw["zenoh_port"], kw["mavlink_port"], int(kw["can_channel"].rsplit(":", 1)[1])}

    assert all(len(ports(kw)) == 3 for _, _, kw in calls)
    overlapping = [(a, b) for i, (_, _, a) in enumerate(calls) for (_, _, b) in calls[i + 1:]
                   if a["_t0"] < b["_t1"] and b["_t0"] < a["_t1"]]
    assert overlapping  # two workers: some runs did run at once
    assert all(not ports(a) & ports(b) for a, b in overlapping)
    assert c["succeeded"] == 5 and c["failed"] == 1
    assert c["failures"][0]["seed"] == 1997 and "gps_receiver" in c["failures"][0]["error"]
    a = c["estimators"]["synth"]
    assert a["runs"] == 5
    # pooled sigma of 5 runs of N(0, diag(0.8, 0.6, 1.5)^2): the generator's values within 5 %
    np.testing.assert_allclose(a["position_error_enu_m"]["std"], [0.8, 0.6, 1.5], rtol=0.05)
    n = a["nees"]
    assert n["runs"] == 5
    lo, hi = stats.chi2.ppf([0.025, 0.975], 15) / 5  # scipy directly: 5 * mean ~ chi2(15)
    assert n["bounds_95"] == pytest.approx([lo, hi], rel=1e-9)
    assert n["fraction_of_times_within_bounds"] == pytest.approx(0.95, abs=0.03)
    assert json.loads((out / "campaign.json").read_text())["failed"] == 1
    assert "seed 1997" in (out / "campaign.md").read_text()


def test_campaign_nees_detects_overconfidence(tmp_path, monkeypatch, make_run_at):
    monkeypatch.setattr(launcher, "run", _fake_launcher(make_run_at, 0.5, []))
    c = campaign.run_campaign("half-doublet", 3, tmp_path / "camp", jobs=1, progress=False,
                              processes=False)
    n = c["estimators"]["synth"]["nees"]
    assert n["mean"] == pytest.approx(12.0, rel=0.1)  # sigma halved -> NEES x 4
    # 3 * mean / 4 ~ chi2(9): the share of times above the upper bound is P(chi2(9) > 3 hi / 4)
    hi = n["bounds_95"][1]
    assert n["fraction_above"] == pytest.approx(stats.chi2.sf(3 * hi / 4, 9), abs=0.03)
    assert n["fraction_of_times_within_bounds"] < 0.2
