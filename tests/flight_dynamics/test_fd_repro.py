"""Fast mode is reproducible: the library is deterministic for a seed (the node writes exactly
these samples); the seed reaches JSBSim's turbulence generator."""

from __future__ import annotations

import dataclasses

from archytas.contracts.truth import csv_line
from archytas.scenario import load_scenario
from emulators.flight_dynamics.sim import FlightSim


def _lines(seed: int, duration_s: float = 20.0) -> list[str]:
    sc = dataclasses.replace(load_scenario("approach"), seed=seed)  # light turbulence + wind
    sim = FlightSim(sc)
    out = [csv_line(st) for st in sim.run(duration_s)]
    sim.close()
    return out


def test_same_seed_gives_identical_truth_rows():
    a, b = _lines(7), _lines(7)
    assert len(a) == 20 * 200 + 1
    assert a == b


def test_another_seed_gives_other_turbulence():
    a, b = _lines(7), _lines(8)
    assert a[0] == b[0]  # same trimmed start
    assert a[-1] != b[-1]
