"""An independent engine resolves the ambiguities from the recorded wires: RTKLIB 2.4.3
(Debian's ``rtklib``: ``convbin`` to RINEX 3.03, ``rnx2rtkp`` kinematic L1 GPS, continuous AR,
ratio 3; ``tests/rtk_wire/rtklib.py``) on the approach, seed 7, the station's ARP from its own
1005 / 1006, RTKLIB's fixed positions against the run's truth antenna track.

One bench run (the station's default 1004 message set, its wires as recorded); the MSM4 and
MSM7 sets are the same flight's wires recorded again from its truth (``rerecord``: the nodes'
emulator objects fed ``truth.bin``).  Measured (docs/rtk_wire.md), seed 7: forward-only ~16 %
fixed (first fix after ~3.5 min), forward + backward 100 %, fixed errors ~1.5 cm H95 / V95.

Tolerances: fixed H95 / V95 <= 5 cm and every fixed epoch within 10 cm (a wrong integer on L1
is >= 19 cm): the double-difference residuals the emulator leaves over 0.1-6.5 km are the
ionospheric gradient (4 mm/km x obliquity: 2-6 cm at 5 km), the troposphere over the 355 m
height difference (cm at 10 deg), carrier multipath (1 % of the code's: mm) and PLL noise (mm),
which a float-then-fixed L1 solution turns into cm-level positions; forward + backward fix rate
>= 80 %.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.rtk_wire.rerecord import rerecord
from tests.rtk_wire.rtklib import evaluate, have_rtklib, solve

pytestmark = [
    pytest.mark.integration, pytest.mark.bench,
    pytest.mark.skipif(not have_rtklib(), reason="RTKLIB (convbin, rnx2rtkp) not installed: "
                       "apt-get install rtklib (scripts/test.sh installs it)"),
    pytest.mark.timeout(1800),
]


@pytest.fixture(scope="module")
def approach_run(tmp_path_factory) -> Path:
    from archytas.app.launcher import run

    out = tmp_path_factory.mktemp("rtk") / "approach-s7"
    rep = run("approach", out, {"seed": 7}, progress=False)
    assert not rep.get("failed"), rep.get("failed")
    return out


def _check(run_dir: Path, work: Path, label: str) -> None:
    comb = evaluate(run_dir, solve(run_dir, work / "c", "combined"))
    fwd = evaluate(run_dir, solve(run_dir, work / "f", "forward"))
    print(f"{label} combined: {comb.line()}\n{label} forward: {fwd.line()}")
    assert comb.fix_rate >= 0.8, comb.line()
    assert comb.fixed_h95_m <= 0.05 and comb.fixed_v95_m <= 0.05, comb.line()
    assert comb.fixed_h_max_m <= 0.10 and comb.fixed_v_max_m <= 0.10, comb.line()  # no wrong fix
    if fwd.fixed:  # forward only: fewer fixes (L1, a 4-min approach), but never a wrong one
        assert fwd.fixed_h_max_m <= 0.10 and fwd.fixed_v_max_m <= 0.10, fwd.line()
    # the station's first seconds: no phase until its half cycles are resolved
    assert comb.epochs >= 0.95 * 260


def test_rtklib_fixes_the_recorded_1004_wires(approach_run, tmp_path):
    _check(approach_run, tmp_path, "1004")


@pytest.mark.parametrize("observations", ["msm4", "msm7"])
def test_rtklib_fixes_msm_wires(approach_run, tmp_path, observations):
    rr = rerecord(approach_run, tmp_path / observations, observations=observations)
    _check(rr, tmp_path / f"w-{observations}", observations)
