"""A fixed run folder and the digests of its replay: the proof that a change of the navigation
computer's structure leaves its output byte for byte unchanged.

The run folder is regenerated from fixed inputs (``tests.helpers.nav_wiresim.WireSim``: seeded
code noise, a Doppler, a carrier with a slip, an IMU gap of 0.3 s, a DGPS link that stops at
30 s), so nothing binary is committed; ``tests/data/golden_replay.json`` holds the SHA-256 of
every CSV the replay writes for each estimator (and with carrier smoothing).

    python -m tests.helpers.golden_replay            # print the digests of today's code
    python -m tests.helpers.golden_replay --update   # write them (a deliberate output change)

An output change must be deliberate: its own commit, which says what changed and why.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

from nav_computer.replay import replay_run
from tests.helpers.nav_wiresim import WireSim, record_run_folder, scenario

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_replay.json"
DURATION_S = 40.0
GAP_S = (12.0, 12.3)  # CAN frames of these sample times never arrive (a bus-off, say)
BASE_UNTIL_S = 30.0
VARIANTS: dict[str, tuple[str, dict[str, object] | None]] = {
    "ekf": ("ekf", None),
    "complementary": ("complementary", None),
    "ekf-hatch": ("ekf", {"use_carrier_smoothing": True}),
}


def make_run(run: Path) -> Path:
    sc = scenario()
    t0 = sc.time.start_gps.seconds
    sim = WireSim(sc, carrier=True, doppler=True, code_noise_m=0.8, noise_seed=11,
                  slips=[(7, t0 + 20.0, 3.0)])
    ev = sim.wires(DURATION_S, base_until_s=BASE_UNTIL_S)
    ev = [e for e in ev if not (e[1] == "can" and GAP_S[0] < e[0] - t0 <= GAP_S[1])]
    record_run_folder(run, ev, sc)
    return run


def digests(work: Path) -> dict[str, dict[str, str]]:
    run = make_run(work / "run")
    out: dict[str, dict[str, str]] = {}
    for tag, (estimator, overrides) in VARIANTS.items():
        o = work / tag
        nav = replay_run(run, estimator, o, config_overrides=overrides, tag=tag)
        files = [nav, nav.with_name(f"innovations_{tag}.csv")]
        out[tag] = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}
        out[tag]["rows"] = str(nav.read_text().count("\n"))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--update", action="store_true", help=f"write {GOLDEN}")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        got = digests(Path(d))
    text = json.dumps(got, indent=2, sort_keys=True) + "\n"
    if a.update:
        GOLDEN.write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
