"""The campaign's aggregated Stanford diagram and its table, on synthetic data (no processes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archytas.app import campaign_report, campaign_table
from archytas.app.campaign_worker import STANFORD_BINS_PER_AL, flatten, stanford_histogram
from ground_station import metrics


def test_summed_histograms_give_the_stanford_regions_of_the_pooled_samples():
    """Reference: ``metrics.stanford_counts`` on all samples of three runs pooled.  Unavailable
    and hazardously misleading are exact (the alert limit is a bin edge); nominal vs misleading
    can differ only by the samples in the error = PL diagonal's own bins."""
    rng = np.random.default_rng(3)
    al = 10.0
    runs = [(np.abs(rng.normal(0, 4, 5000)), np.abs(rng.normal(8, 4, 5000))) for _ in range(3)]
    runs[1][1][:50] = np.inf  # an unavailable PL
    runs[2][1][:20] = np.nan  # not computed: in no region
    h = np.sum([np.asarray(stanford_histogram(e, p, al)) for e, p in runs], axis=0)
    got = campaign_report._regions(h, STANFORD_BINS_PER_AL)
    e_all = np.concatenate([e for e, _ in runs])
    p_all = np.concatenate([p for _, p in runs])
    ref = metrics.stanford_counts(e_all, p_all, al)
    assert got["samples"] == ref["samples"] == 15000 - 20
    assert got["unavailable"] == ref["unavailable"]
    assert got["hazardously_misleading"] == ref["hazardously_misleading"] > 0
    assert got["nominal"] + got["misleading"] == ref["nominal"] + ref["misleading"]
    w = al / STANFORD_BINS_PER_AL
    same_bin = np.sum((np.floor(e_all / w) == np.floor(p_all / w)) & (p_all <= al)
                      & (e_all > p_all))
    assert abs(got["misleading"] - ref["misleading"]) <= same_bin


def test_table_round_trip_keeps_types_inf_and_missing(tmp_path):
    rows = [{"cell": 0, "seed": 2, "ekf.h": 1.5, "ekf.pl": math.inf, "ekf.n": 3, "ok": True,
             "first_alarm": None, "meta.wall_s": 9.0},
            {"cell": 0, "seed": 1, "ekf.h": 2, "ekf.n": 4, "ok": False, "first_alarm": "wire:x",
             "meta.wall_s": 8.0}]
    paths = campaign_table.write_table(rows, tmp_path)
    back = campaign_table.read_table(tmp_path / "campaign.parquet")
    assert [r["seed"] for r in back] == [1, 2]  # sorted by cell, seed
    assert back[0]["ekf.h"] == 2.0 and isinstance(back[0]["ekf.h"], float)
    assert back[1]["ekf.pl"] == math.inf and back[0]["ekf.pl"] is None
    assert back[0]["ekf.n"] == 4 and back[1]["ok"] is True and back[1]["first_alarm"] is None
    assert campaign_table.columns(rows)[:2] == ["cell", "seed"]
    assert campaign_table.columns(rows)[-1] == "meta.wall_s"
    assert "meta.wall_s" not in campaign_table.figure_columns(rows)
    csv = open(paths["csv"]).read().splitlines()
    assert csv[0].startswith("cell,seed,") and csv[2].split(",")[2] == "1.5"


def test_flatten_names_every_figure():
    d = {"a": {"b": [1.0, 2.0], "plots": {"x": "x.png"}}, "flags_seen": ["dgps", "coasting"],
         "n": None}
    assert flatten(d, "ekf") == {"ekf.a.b.0": 1.0, "ekf.a.b.1": 2.0,
                                 "ekf.flags_seen": "dgps|coasting", "ekf.n": None}


def test_monte_carlo_nees_bounds_are_chi_square():
    from scipy import stats

    rng = np.random.default_rng(0)
    t = np.arange(0, 100, 0.1)
    series = [(t, rng.chisquare(3, len(t))) for _ in range(10)]
    mc = campaign_report.monte_carlo_nees(series)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 30) / 10  # 10 * mean ~ chi2(30)
    assert mc["bounds_95"] == pytest.approx([lo, hi], rel=1e-9)
    # consistent by construction: inside at about 95 % of the 1000 times (binomial sd 0.7 %)
    assert mc["fraction_of_times_within_bounds"] == pytest.approx(0.95, abs=0.025)
