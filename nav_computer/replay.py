"""Replay: the navigation computer alone on the recorded wires of a run folder, as fast as it can.

    python -m nav_computer.replay RUNFOLDER --estimator ekf [--out DIR] [--mavlink ENDPOINT]
        [--set FIELD=VALUE ...] [--tag TAG]

Reads ``scenario.toml`` (the scenario as run), ``can.log`` (candump -L, timestamps = sample time),
``rover.ubx`` and ``base.rtcm3`` (the bytes as they crossed Zenoh), and writes
``nav_<tag>.csv`` and ``innovations_<tag>.csv`` into ``--out`` (default: the run folder) plus
``reports/nav_replay_<tag>.json``; the tag defaults to the estimator's name.

Configuration variants (the seed's Table 4.2 matrix): ``--set`` overrides fields of
``EstimatorConfig`` (``--set use_accelerometers=false --tag complementary-noaccel``), the
values parsed by the field's type (bool: true/false/1/0/yes/no; int; float); from Python
``replay_run(run, "complementary", config_overrides={"use_accelerometers": False},
tag="complementary-noaccel")``.

The output is identical to the live run's for the same estimator because both drive the same
``NavComputer`` with the same frames, and the fusion order is fixed by measurement time alone
(``nav_computer.horizon``: ordering rule).  Replay feeds the wires in measurement order -- before
each IMU sample, every rover and base item tagged at or before it -- so nothing is late; a live run
whose report shows ``late == 0`` and no parameter changes is reproduced byte for byte.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

from archytas.runio import write_json_atomic
from archytas.scenario import apply_overrides, load_scenario
from archytas.wirelog import BASE_RTCM3, CAN_LOG, ROVER_UBX, iter_can_log
from nav_computer.core import NavComputer
from nav_computer.estimators import EstimatorConfig
from nav_computer.tuning import default_params


def _read(path: Path) -> bytes:
    return path.read_bytes() if path.exists() else b""


_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


def config_with_overrides(base: EstimatorConfig,
                          overrides: dict[str, Any] | None) -> EstimatorConfig:
    """``base`` with some fields replaced; strings are parsed by the field's type (CLI).
    Unknown fields and unparsable values raise ValueError naming the allowed ones."""
    if not overrides:
        return base
    kinds = {f.name: type(getattr(base, f.name)) for f in fields(EstimatorConfig)}
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in kinds:
            raise ValueError(f"unknown EstimatorConfig field {key!r}; fields: {', '.join(kinds)}")
        kind = kinds[key]
        if isinstance(value, str):
            v = value.strip()
            if kind is bool:
                if v.lower() not in _TRUE | _FALSE:
                    raise ValueError(f"{key}: {value!r} is not a boolean (true/false)")
                value = v.lower() in _TRUE
            elif kind is int:
                value = int(v)
            elif kind is float:
                value = float(v)
            elif kind is tuple:
                value = tuple(float(x) for x in v.strip("()[]").split(",") if x.strip())
        elif kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif kind is bool and not isinstance(value, bool):
            raise ValueError(f"{key}: {value!r} is not a boolean")
        out[key] = value
    return dc_replace(base, **out)


def replay(run_dir: Path, estimator: str, out_dir: Path | None = None,
           mavlink: list[str] | None = None, config_overrides: dict[str, Any] | None = None,
           tag: str | None = None) -> NavComputer:
    """Run the nav computer over a run folder's wires; returns the finished ``NavComputer``."""
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else run_dir
    sc = apply_overrides(load_scenario(str(run_dir / "scenario.toml")),
                         {"nav.estimator": estimator}, env={})
    nav, est = default_params(sc)
    est = config_with_overrides(est, config_overrides)
    nc = NavComputer(sc, estimator, out_dir, mavlink_endpoints=mavlink, nav_params=nav,
                     est_config=est, tag=tag)
    # the GNSS wires are ordered streams: decode them whole, in stream order, with the drivers
    rover = nc.ubx_drv.feed(_read(run_dir / ROVER_UBX))
    base = nc.rtcm_drv.feed(_read(run_dir / BASE_RTCM3))
    lat = nc.params.nav.base_latency_s
    ir = ib = 0
    nr, nb = len(rover), len(base)
    next_r = rover[0][0] if nr else float("inf")
    next_b = base[0][0] + lat if nb else float("inf")
    can_path = run_dir / CAN_LOG
    msgs = iter_can_log(can_path) if can_path.exists() else iter(())
    feed_can = nc.imu_drv.feed
    on_imu = nc.on_imu
    for msg in msgs:
        s = feed_can(msg)
        if s is None:
            continue
        t = s.t_s
        while next_r <= t:
            nc.push_rover(*rover[ir])
            ir += 1
            next_r = rover[ir][0] if ir < nr else float("inf")
        while next_b <= t:
            nc.push_base(*base[ib])
            ib += 1
            next_b = base[ib][0] + lat if ib < nb else float("inf")
        on_imu(s)
    for item in rover[ir:]:
        nc.push_rover(*item)
    for item in base[ib:]:
        nc.push_base(*item)
    nc.finish()
    return nc


def replay_run(run_dir: Path, estimator: str, out_dir: Path | None = None,
               config_overrides: dict[str, Any] | None = None, tag: str | None = None) -> Path:
    """Replay a run folder with one estimator (and optionally EstimatorConfig overrides);
    returns the path of ``nav_<tag>.csv`` (tag defaults to the estimator's name).

    The lead's end-to-end test compares it byte for byte with the live run's file."""
    nc = replay(Path(run_dir), estimator, out_dir, config_overrides=config_overrides, tag=tag)
    rep = nc.report()
    rep["config_overrides"] = {k: (list(v) if isinstance(v, tuple) else v)
                               for k, v in (config_overrides or {}).items()}
    nav_path = nc.files.nav_path
    nc.close()
    rdir = nav_path.parent / "reports"
    rdir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(rdir / f"nav_replay_{nc.tag}.json", rep)
    return nav_path


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items:
        key, eq, value = it.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--set {it!r}: expected FIELD=VALUE")
        out[key.strip()] = value
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m nav_computer.replay",
                                description="run the nav computer on a run folder's recorded wires")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--estimator", required=True, help="complementary | ekf")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the run folder)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override an EstimatorConfig field (repeatable), e.g. use_accelerometers=false",
    )
    p.add_argument("--tag", default=None, help="names the outputs (default: the estimator)")
    a = p.parse_args(argv)
    if not (a.run_dir / "scenario.toml").exists():
        print(f"replay: {a.run_dir} has no scenario.toml (not a run folder)", file=sys.stderr)
        return 2
    try:
        overrides = _parse_sets(a.set)
        config_with_overrides(EstimatorConfig(), overrides)  # refuse bad input before running
    except ValueError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    path = replay_run(a.run_dir, a.estimator, a.out, config_overrides=overrides or None,
                      tag=a.tag)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
