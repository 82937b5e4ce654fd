"""``archytas`` console script: one entry, one subcommand per job.

    archytas run SCENARIO [--out DIR] [--seed N] [--duration S] [--profile P] [--estimator E]
        [--mode M]
    archytas up SCENARIO [--no-gnss-bridge] [--gnss-listen HOST]
                                          realtime bench for a ground station, until Ctrl-C
    archytas report RUNFOLDER             re-evaluate a run folder
    archytas replay RUNFOLDER --estimator E [--out DIR] [--set FIELD=VALUE] [--tag TAG]
    archytas campaign SCENARIO --runs N [--sweep KEY=V1,V2] [--scheduler tcp://HOST:8786]
    archytas fault ...                    runtime fault command on Zenoh
    archytas scenarios                    list scenarios

Unknown and abbreviated flags are refused (exit 2) with the subcommand's valid flags listed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import NoReturn

from archytas.scenario import ConfigError, available

# subcommands run by another module's own parser: (name, module, entry function, help)
DELEGATED: tuple[tuple[str, str, str, str], ...] = (
    ("replay", "nav_computer.replay", "main",
     "run the nav computer alone on a run folder's wires"),
    ("campaign", "archytas.app.campaign", "cli",
     "Monte Carlo over seeds and parameter sweeps, on Dask (docs/campaigns.md)"),
    ("fault", "emulators.fault_injector", "cli", "inject a fault at run time (Zenoh)"),
)

EXAMPLES = {
    "run": "example: archytas run approach --seed 3 --profile modern --out runs/a3",
    "up": "example: archytas up approach --dashboard-port 8765",
    "report": "example: archytas report runs/a3",
    "scenarios": "example: archytas scenarios",
}


class StrictParser(argparse.ArgumentParser):
    """argparse that refuses unknown flags with the valid ones listed (a misspelt flag must never
    run with the default instead), and no prefix abbreviations: an abbreviation would change its
    meaning the day a longer flag sharing its prefix is added."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def valid_flags(self) -> list[str]:
        return sorted(o for a in self._actions for o in a.option_strings)

    def error(self, message: str) -> NoReturn:
        if message.startswith("unrecognized arguments"):
            message += f"\nvalid options of '{self.prog}': {', '.join(self.valid_flags())}"
        super().error(message)  # prints the usage and exits 2


def _overrides(a: argparse.Namespace) -> dict:
    return {
        "seed": a.seed,
        "duration_s": a.duration,
        "mode": a.mode,
        "gnss.profile": a.profile,
        "imu.grade": a.imu_grade,
        "nav.estimator": a.estimator,
    }


def _add_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default="approach",
        help=f"scenario name or TOML path (default approach; available: {', '.join(available())})",
    )
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default runs/<scenario>-<time>-s<seed>); must be new or empty")
    p.add_argument("--force", action="store_true",
                   help="reuse a non-empty --out: its contents move into previous-<time>/")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--duration", type=float, default=None, help="sim seconds")
    p.add_argument("--profile", default=None, help="GNSS error profile: thesis-1994 | modern")
    p.add_argument("--estimator", default=None, help="complementary | ekf")
    p.add_argument("--imu-grade", default=None)
    p.add_argument("--mode", default=None, help="fast | realtime")


def _print_summary(report: dict) -> None:
    nav = report.get("navigation") or {}
    print()
    print(f"scenario {report.get('scenario')}  seed {report.get('seed')}  profile "
          f"{report.get('profile')}  "
          f"sim {report.get('sim_duration_s')} s  wall {report.get('wall_s')} s  "
          f"x{report.get('realtime_factor')} real time")
    table = report.get("table_text")
    if table:
        print(table)
    elif nav:
        w = max([len("estimator"), *map(len, nav)]) + 2
        print(f"{'estimator':<{w}}{'mean E/N/U (m)':<28}{'std E/N/U (m)':<28}"
              f"{'H95 (m)':>9}{'V95 (m)':>9}")
        for name, r in nav.items():
            pe = r.get("position_error_enu_m", {})
            mean = "/".join(f"{x:.2f}" for x in pe.get("mean", []))
            std = "/".join(f"{x:.2f}" for x in pe.get("std", []))
            print(f"{name:<{w}}{mean:<28}{std:<28}{r.get('horizontal_95_m', float('nan')):>9.2f}"
                  f"{r.get('vertical_95_m', float('nan')):>9.2f}")
    run_dir = Path(report.get("run_dir", "."))
    rep = run_dir / "report.md"
    print(f"report: {rep if rep.exists() else run_dir / 'report.json'}")


def cmd_run(a) -> int:
    from archytas.app.launcher import NodeFailed, run

    try:
        report = run(a.scenario, a.out, _overrides(a), progress=not a.quiet,
                     dashboard_port=a.dashboard_port, force=a.force)
    except NodeFailed as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    _print_summary(report)
    return 0


def cmd_up(a) -> int:
    from archytas.app.launcher import up

    ov = _overrides(a)
    ov["gnss_bridge.enabled"] = False if a.no_gnss_bridge else None  # None: up's default (on)
    ov["gnss_bridge.listen_host"] = a.gnss_listen
    return up(a.scenario, a.out, ov, dashboard_port=a.dashboard_port,
              mavlink_port=a.mavlink_port, zenoh_port=a.zenoh_port, force=a.force)


def cmd_report(a) -> int:
    from archytas.app import runfolder

    run_dir = a.run_folder.resolve()
    if not (run_dir / "scenario.toml").exists():
        print(f"error: {run_dir} is not a run folder (no scenario.toml)", file=sys.stderr)
        return 2
    old = {}
    if (run_dir / "report.json").exists():
        old = json.loads((run_dir / "report.json").read_text())
    meta = {k: old[k] for k in ("scenario", "seed", "profile", "imu_grade", "estimator", "mode",
                                "start_utc", "start_local", "start_gps_week", "start_gps_tow_s",
                                "wall_s", "nodes_skipped") if k in old}
    meta["run_dir"] = str(run_dir)
    meta.setdefault("wall_s", None)
    _print_summary(runfolder.finalize(run_dir, meta))
    return 0


def _delegate(module: str, entry: str, argv: list[str]) -> int:
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        print(f"error: {module} is not available: {exc}", file=sys.stderr)
        return 2
    return int(getattr(mod, entry)(argv) or 0)


def _parser() -> tuple[StrictParser, dict[str, StrictParser]]:
    """The top parser and its own subcommands' parsers (for their error messages)."""
    p = StrictParser(prog="archytas", description="DGPS/INS autoland HIL bench",
                     epilog="examples:\n  " + "\n  ".join(
                         [e.removeprefix("example: ") for e in EXAMPLES.values()]
                         + ["archytas replay runs/a3 --estimator complementary",
                            "archytas fault inject --target gps_receiver --type off "
                            "--duration 5"]))
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=StrictParser)
    r = sub.add_parser("run", help="run a scenario end to end (fast mode) and write a run folder",
                       epilog=EXAMPLES["run"])
    _add_overrides(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--dashboard-port", type=int, default=0,
                   help="0 = no dashboard (default in run)")
    u = sub.add_parser("up", help="bring the bench up in realtime mode until Ctrl-C",
                       epilog=EXAMPLES["up"])
    _add_overrides(u)
    u.add_argument("--dashboard-port", type=int, default=8765)
    u.add_argument("--mavlink-port", type=int, default=None,
                   help="udp port of the bench's own monitor (default: a free one; ground "
                        "stations get the scenario's [nav] mavlink_out, udp 14550)")
    u.add_argument("--zenoh-port", type=int, default=7447)
    u.add_argument("--no-gnss-bridge", action="store_true",
                   help="do not serve UBX/RTCM 3 on TCP, a pty and NTRIP")
    u.add_argument("--gnss-listen", default=None, metavar="HOST",
                   help="address the GNSS bridge listens on (default 127.0.0.1; scenario "
                        "[gnss_bridge] listen_host)")
    rep = sub.add_parser("report", help="re-evaluate a run folder", epilog=EXAMPLES["report"])
    rep.add_argument("run_folder", type=Path)
    sc = sub.add_parser("scenarios", help="list the scenarios", epilog=EXAMPLES["scenarios"])
    for name, _module, _entry, helptext in DELEGATED:
        # listed for --help only: main() hands these their argv before this parser runs
        sub.add_parser(name, help=f"{helptext} (archytas {name} --help)", add_help=False)
    return p, {"run": r, "up": u, "report": rep, "scenarios": sc}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # a delegated subcommand gets every argument after its name, unparsed here: its own parser
    # knows its flags and refuses unknown ones
    if argv and argv[0] in {d[0] for d in DELEGATED}:
        name, module, entry, _ = next(d for d in DELEGATED if d[0] == argv[0])
        try:
            return _delegate(module, entry, argv[1:])
        except ConfigError as exc:
            print(f"configuration error: {exc}", file=sys.stderr)
            return 2
    p, subs = _parser()
    a, extra = p.parse_known_args(argv)
    if extra:  # refused by the subcommand's parser, so the message lists its own flags
        subs.get(a.cmd, p).error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        if a.cmd == "run":
            return cmd_run(a)
        if a.cmd == "up":
            return cmd_up(a)
        if a.cmd == "report":
            return cmd_report(a)
        if a.cmd == "scenarios":
            from archytas.scenario import load_scenario

            for n in available():
                print(f"{n:<16}{load_scenario(n).description}")
            return 0
        p.error(f"subcommand {a.cmd!r} has no handler")
    except ConfigError as exc:
        print(f"configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
