"""Coverage-guided fuzzing of the wire parsers with atheris (libFuzzer for CPython).

    python -m bench.fuzz TARGET [--runs N] [--max-time S]     one target
    python -m bench.fuzz --all [--runs N] [--max-time S]      every target, one after the other,
                                                              then bench/results/fuzz.md
    python -m bench.fuzz --merge [TARGET...]                  minimise the kept corpus
    python -m bench.fuzz --seeds RUN_DIR                      (re)build the seed corpus
    python -m bench.fuzz --list

Targets: bench/fuzz/targets.py (what "clean" means for each: docs/fuzzing.md).  Each run is a
child process (libFuzzer exits the process when done) that instruments the project's modules and
the third-party parsers (``atheris.instrument_imports``), reads the kept corpus
tests/fuzz/corpus/<target>/ and writes what it discovers to a scratch corpus
(``--work-dir``/<target>, default /tmp/archytas-fuzz), never into the kept one (``--merge``
folds the scratch corpus into the kept one, minimised by libFuzzer's ``-merge=1``).  A crash is
written to <work-dir>/crashes/<target>/; the run stops at the first.
One fuzzer at a time (the machine is shared): targets run sequentially.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORPUS = ROOT / "tests" / "fuzz" / "corpus"
RESULTS = ROOT / "bench" / "results"


def _child(target: str, fuzzer_args: list[str]) -> None:
    """In the child: instrument, load, fuzz (never returns)."""
    import atheris

    from bench.fuzz import targets as T

    fn = T.TARGETS[target]
    seeds = sorted((CORPUS / target).glob("*")) if (CORPUS / target).is_dir() else []
    with atheris.instrument_imports(include=list(T.INSTRUMENT_BY_TARGET.get(target,
                                                                             T.INSTRUMENT))):
        # the targets import lazily: one pass over the seeds imports (and so instruments)
        # every module the target reaches
        for s in seeds[:50] + [None]:
            try:
                fn(s.read_bytes() if s is not None else b"")
            except Exception:  # noqa: BLE001, S110 -- a seed that fails is reported by the fuzzer
                pass
    atheris.instrument_func(fn)

    def one(data: bytes) -> None:
        fn(data)

    # libFuzzer re-executes argv[0] for -merge=1 (and -fork): a launcher that can be executed
    launcher = Path(tempfile.gettempdir()) / f"archytas-fuzz-{target}.sh"
    launcher.write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m bench.fuzz --child "
                        f"{target} -- \"$@\"\n")
    launcher.chmod(0o755)
    atheris.Setup([str(launcher), *fuzzer_args], one)
    atheris.Fuzz()


_STAT = re.compile(r"stat::(\w+):\s+(\d+)")
_COV = re.compile(r"#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+)(?: corp: (\d+)/(\S+))?.*?exec/s: (\d+)")


def run_target(target: str, runs: int, max_time: float, work: Path, max_len: int | None = None,
               extra: list[str] | None = None) -> dict:
    from bench.fuzz.targets import MAX_LEN

    max_len = max_len or MAX_LEN.get(target, 4096)
    wdir = work / target
    cdir = work / "crashes" / target
    wdir.mkdir(parents=True, exist_ok=True)
    cdir.mkdir(parents=True, exist_ok=True)
    before = set(os.listdir(cdir))
    seeds = CORPUS / target
    args = [str(wdir)] + ([str(seeds)] if seeds.is_dir() else []) + [
        f"-runs={runs}", f"-max_total_time={int(max_time)}", f"-max_len={max_len}",
        "-timeout=20", "-rss_limit_mb=3072", "-print_final_stats=1",
        f"-artifact_prefix={cdir}/", *(extra or [])]
    env = _env()
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "bench.fuzz", "--child", target, "--", *args],
                       capture_output=True, text=True, env=env, cwd=str(ROOT), check=False)
    wall = time.monotonic() - t0
    log = p.stderr
    (work / f"{target}.log").write_text(p.stdout + log)
    stats = {k: int(v) for k, v in _STAT.findall(log)}
    cov = _COV.findall(log)
    last = cov[-1] if cov else None
    crashes = sorted(set(os.listdir(cdir)) - before)
    execs = stats.get("number_of_executed_units", int(last[0]) if last else 0)
    return {
        "target": target,
        "executions": execs,
        "wall_s": round(wall, 1),
        "exec_per_s": stats.get("average_exec_per_sec", int(last[5]) if last else 0),
        "coverage": int(last[1]) if last else 0,
        "features": int(last[2]) if last else 0,
        "corpus_units": int(last[3]) if last and last[3] else None,
        "peak_rss_mb": stats.get("peak_rss_mb"),
        "new_crashes": crashes,
        "exit": p.returncode,
        "crash_excerpt": _excerpt(log) if crashes or p.returncode not in (0,) else "",
    }


def _env() -> dict[str, str]:
    """The child's environment: the repository first on the path, the caller's path kept."""
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))


def _excerpt(log: str) -> str:
    i = log.find("=== Uncaught Python exception")
    if i < 0:
        i = log.find("==ERROR")
    return log[i:i + 1500] if i >= 0 else log[-800:]


def merge(targets: list[str], work: Path, max_files: int = 35) -> None:
    """Fold the scratch corpus into the kept one, minimised (libFuzzer ``-merge=1``: the
    smallest set of inputs that keeps every coverage feature), then capped at ``max_files``
    per target (the repository keeps a few hundred files: some features are given up) plus the
    crash inputs."""
    for t in targets:
        seeds = CORPUS / t
        new = work / f"merged-{t}"
        shutil.rmtree(new, ignore_errors=True)
        new.mkdir(parents=True)
        srcs = [str(d) for d in (seeds, work / t) if d.is_dir()]
        subprocess.run([sys.executable, "-m", "bench.fuzz", "--child", t, "--", "-merge=1",
                        "-max_len=4096", str(new), *srcs], capture_output=True, env=_env(),
                       cwd=str(ROOT), check=False)
        files = sorted(new.iterdir())
        if not files:
            print(f"{t}: merge produced nothing; kept corpus unchanged")
            continue
        # the inputs of crashes found stay whatever their coverage (they are regressions)
        keep = [f for f in seeds.glob("crash-*")] if seeds.is_dir() else []
        tmp_keep = work / f"keep-{t}"
        shutil.rmtree(tmp_keep, ignore_errors=True)
        tmp_keep.mkdir(parents=True)
        for f in keep:
            shutil.copy(f, tmp_keep / f.name)
        files = [f for f in files if f.name not in {k.name for k in keep}]
        if len(files) > max_files:  # small kept corpus: evenly spaced over the sizes
            by_size = sorted(files, key=lambda f: (f.stat().st_size, f.name))
            step = len(by_size) / max_files
            files = [by_size[int(k * step)] for k in range(max_files)]
        files += sorted(tmp_keep.iterdir())
        shutil.rmtree(seeds, ignore_errors=True)
        seeds.mkdir(parents=True)
        for f in files:
            shutil.copy(f, seeds / f.name)
        print(f"{t}: kept corpus {len(files)} files, {sum(f.stat().st_size for f in files)} B")


def write_report(results: list[dict], runs: int, max_time: float) -> None:
    from bench.fuzz.findings import FINDINGS

    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "fuzz.json").write_text(json.dumps(
        {"runs_cap": runs, "max_time_s": max_time, "results": results}, indent=1) + "\n")
    import platform

    lines = [
        "# Coverage-guided fuzzing (atheris / libFuzzer)",
        "",
        f"Written by `python -m bench.fuzz --all --runs {runs} --max-time {int(max_time)}` on "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
        f"(Python {platform.python_version()}, {os.cpu_count()} shared cores, other "
        f"jobs running).  Each target stops at "
        f"{runs:,} executions or {int(max_time)} s, whichever comes first; the kept corpus "
        "tests/fuzz/corpus/<target>/ is the starting point.  cov / ft: libFuzzer's coverage "
        "counters and features (edges of the instrumented project modules and pyubx2 / pyrtcm) "
        "at the end of the run.",
        "",
        "| target | executions | wall s | exec/s | cov | ft | corpus | crashes this run | "
        "found and fixed (regression test) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for r in results:
        fixed = [f for f in FINDINGS if f["target"] == r["target"]]
        fx = "; ".join(f"{f['what']} (`{f['test']}`)" for f in fixed) or "-"
        lines.append(
            f"| {r['target']} | {r['executions']:,} | {r['wall_s']} | {r['exec_per_s']} | "
            f"{r['coverage']} | {r['features']} | {r['corpus_units'] or '-'} | "
            f"{len(r['new_crashes'])} | {fx} |")
    total = sum(r["executions"] for r in results)
    crashes = sum(len(r["new_crashes"]) for r in results)
    lines += ["", f"Total executions: {total:,}; crashes in this run: {crashes}; crashes found "
              f"earlier and fixed: {len(FINDINGS)}.", ""]
    for r in results:
        if r["new_crashes"]:
            lines += [f"## {r['target']}: crash", "", "```", r["crash_excerpt"], "```", ""]
    (RESULTS / "fuzz.md").write_text("\n".join(lines))
    print(f"wrote {RESULTS / 'fuzz.md'}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        target, rest = argv[1], argv[3:] if argv[2:3] == ["--"] else argv[2:]
        _child(target, rest)
        return 0
    from bench.fuzz.targets import TARGETS

    ap = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("targets", nargs="*", help=", ".join(TARGETS))
    ap.add_argument("--all", action="store_true")
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--max-time", type=float, default=180.0)
    ap.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "archytas-fuzz")
    ap.add_argument("--merge", action="store_true")
    ap.add_argument("--max-files", type=int, default=35, help="per target, with --merge")
    ap.add_argument("--seeds", type=Path, metavar="RUN_DIR")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--no-report", action="store_true")
    a = ap.parse_args(argv)
    if a.list:
        print("\n".join(TARGETS))
        return 0
    if a.seeds is not None:
        from bench.fuzz.seeds import build

        build(a.seeds, CORPUS)
        return 0
    names = list(TARGETS) if a.all or (a.merge and not a.targets) else a.targets
    bad = [n for n in names if n not in TARGETS]
    if bad or not names:
        ap.error(f"unknown target(s) {bad}; choose from {', '.join(TARGETS)} or --all")
    try:
        import atheris  # noqa: F401
    except ImportError:
        print("atheris is not installed (pip install atheris; CPython 3.11 manylinux wheels); "
              "the corpus replay test (tests/fuzz/test_corpus_replay.py) needs no atheris",
              file=sys.stderr)
        return 2
    if a.merge:
        merge(names, a.work_dir, a.max_files)
        return 0
    results = []
    for n in names:
        r = run_target(n, a.runs, a.max_time, a.work_dir)
        results.append(r)
        print(f"{n:<16} {r['executions']:>9,} execs {r['wall_s']:>6} s {r['exec_per_s']:>6}/s "
              f"cov {r['coverage']:>5} ft {r['features']:>6} crashes {len(r['new_crashes'])}"
              + (f"  -> {a.work_dir / 'crashes' / n}" if r["new_crashes"] else ""), flush=True)
    if a.all and not a.no_report:
        write_report(results, a.runs, a.max_time)
    return 1 if any(r["new_crashes"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
