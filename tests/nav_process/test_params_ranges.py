"""Every nav computer parameter is ranged: PARAM_SET refuses, with the reason, what would divide
by zero or make a covariance singular (GATE_SIGMA = 0, HATCH_WINDOW = 0), what is not finite,
not an integer for an integer parameter or not 0/1 for a boolean; the value in force then stays.

Reference for "cannot crash": the estimators themselves (both), flown over the deterministic
sensor simulator with every parameter at one end of its range at once."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from nav_computer.estimators import EstimatorConfig, make_estimator
from nav_computer.params import EST_RANGES, NAV_RANGES, NavParams, ParamStore
from tests.helpers.estsim import ORIGIN, SimConfig, run_estimator, simulate


def _store() -> ParamStore:
    return ParamStore(NavParams(), EstimatorConfig())


@pytest.mark.parametrize("pid", ["GATE_SIGMA", "HATCH_WINDOW"])
def test_zero_gate_and_zero_hatch_window_are_refused_and_the_value_in_force_stays(pid):
    # GIVEN the default parameters
    st = _store()
    before = st.get(pid)
    # WHEN a GCS sets the parameter to 0
    with pytest.raises(ValueError, match=rf"^{pid}=0 not in \[") as exc:
        st.set(pid, 0.0)
    # THEN it is refused with the reason (division by zero), and nothing changed
    assert "divide" in str(exc.value)
    assert st.get(pid) == before and st.changes == []


def test_every_parameter_has_a_range_and_its_default_lies_inside():
    st = _store()
    est_scalars = {f.name for f in fields(EstimatorConfig)
                   if isinstance(getattr(EstimatorConfig(), f.name), (bool, int, float))}
    assert set(NAV_RANGES) == {f.name for f in fields(NavParams)}
    assert set(EST_RANGES) == est_scalars
    for s in st.specs:
        r = s.range
        assert r.lo <= r.hi and r.why, s.param_id
        assert r.lo <= st.get(s.param_id) <= r.hi, s.param_id


def test_each_bound_is_accepted_and_just_beyond_it_refused():
    for s in _store().specs:
        lo, hi = s.range.lo, s.range.hi
        for v in (lo, hi):
            st = _store()
            assert st.set(s.param_id, v) == pytest.approx(v, rel=1e-12), s.param_id
        # beyond: one integer step for integer parameters, a relative 1e-6 (or 1e-9 at 0) else
        step_lo = 1.0 if s.kind in (int, bool) else max(abs(lo) * 1e-6, 1e-30)
        step_hi = 1.0 if s.kind in (int, bool) else max(abs(hi) * 1e-6, 1e-30)
        for v in (lo - step_lo, hi + step_hi):
            st = _store()
            with pytest.raises(ValueError, match=r"not in \["):
                st.set(s.param_id, v)
            assert st.changes == []


@pytest.mark.parametrize(("pid", "value", "why"), [
    ("GATE_SIGMA", math.nan, "not finite"),
    ("GATE_SIGMA", math.inf, "not finite"),
    ("NAV_HORIZON_S", -math.inf, "not finite"),
    ("HATCH_WINDOW", 50.5, "must be an integer"),
    ("RAIM_ENABLED", 0.5, "must be 0 or 1"),
    ("NAV_USE_DGPS", 0.7, "must be 0 or 1"),
])
def test_non_finite_non_integer_and_non_boolean_values_are_refused(pid, value, why):
    st = _store()
    before = st.get(pid)
    with pytest.raises(ValueError, match=why):
        st.set(pid, value)
    assert st.get(pid) == before


def test_the_message_fits_a_statustext():
    """The node repeats the refusal in a STATUSTEXT ("PARAM_SET refused: " + message, 50
    characters): the parameter, its value and the range come first."""
    with pytest.raises(ValueError) as exc:
        _store().set("GATE_SIGMA", 0.0)
    assert len("PARAM_SET refused: " + str(exc.value).split(":")[0]) <= 50


@pytest.mark.parametrize("side", ["lo", "hi"])
def test_both_estimators_fly_with_every_parameter_at_one_end_of_its_range(side):
    # GIVEN every estimator parameter set (through the store) to its lower / upper bound at once
    st = _store()
    for s in st.specs:
        if s.owner == "est":
            st.set(s.param_id, getattr(s.range, side))
    # WHEN 10 s of the simulator's flight are fed to each estimator
    run = simulate(SimConfig(duration_s=10.0, imu_rate_hz=50.0, seed=5))
    for name in ("ekf", "complementary"):
        res = run_estimator(make_estimator(name, st.est, *ORIGIN), run)
        # THEN no exception, and every solution is a finite number (initialised or not)
        assert len(res.t_rel_s) > 0 and np.isfinite(res.err_enu_m).all(), name


def test_a_change_that_could_not_be_applied_is_reverted():
    # GIVEN GATE_SIGMA set to 3
    st = _store()
    st.set("GATE_SIGMA", 3.0)
    # WHEN applying the next value fails in the node, and it reverts
    st.set("GATE_SIGMA", 7.0)
    assert st.revert("GATE_SIGMA", "estimator refused") == 3.0
    # THEN 3 is in force, the change list holds only the kept change, the revert is recorded
    assert st.get("GATE_SIGMA") == 3.0 and st.est.gate_sigma == 3.0
    assert st.changes == [("GATE_SIGMA", 3.0)]
    assert st.reverted == [("GATE_SIGMA", 7.0, "estimator refused")]
    with pytest.raises(KeyError, match="nothing to revert"):
        st.revert("GATE_SIGMA", "twice")
