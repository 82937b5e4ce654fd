"""Fuzz every decoder: >= 1e5 cases each (docs/faults.md section 5, "Bad input"), then a flood of
every bounded
queue.

    python -m bench.bench_fuzz [--cases 100000] [--hyp-cases 2000] [--seed 7] [--only ubx,rtcm3]
                               [--no-flood] [--crash-dir DIR]

Two phases per decoder, the same targets (tests/helpers/fuzz_targets.py: each checks after every
case that the decoder did not raise and that accepted + rejected = fed):
1. hypothesis (structure-aware strategies), ``derandomize=True`` (deterministic; its seed is
   derived from the test), ``--hyp-cases`` cases;
2. a seeded numpy mutation fuzzer (tests/helpers/mutation.py; ``numpy.random.default_rng(seed)``):
   valid frames from the real encoders, AFL-style havoc, most cases re-framed with a correct
   checksum / CRC / signature so they reach the parser.  ``--cases`` cases.

A case that raises (or breaks the books) is a crash: its input is written to ``--crash-dir`` and
the run exits 1.  Printed per decoder: cases, wall s, cases/s, accepted, rejected by reason, peak
RSS (VmHWM of this process, reset before each decoder through /proc/self/clear_refs).
The flood: 1e5+ items into each bounded queue (FaultBoard commands, CAN shim held frames,
Zenoh-link held samples, the nav computer's LiveLoop queue when importable), memory traced
(tracemalloc), drops counted."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings

from tests.helpers import fuzz_targets as T
from tests.helpers import mutation as M

ROOT = Path(__file__).resolve().parents[1]


def _targets():
    """(name, make_target, hypothesis strategy, method, mutation generator)."""
    yield ("fault_commands", T.FaultCommandTarget, T.fault_command_cases, "__call__",
           M.fault_command_cases)
    yield ("scenario_dicts", T.ScenarioTarget, T.scenario_dict_cases, "feed_dict",
           M.scenario_dict_cases)
    yield ("scenario_text", T.ScenarioTarget, T.scenario_text_cases, "feed_text",
           M.scenario_text_cases)
    yield ("mavlink_commands", T.MavlinkTarget, lambda: T.mutated(T.mavlink_corpus()), "__call__",
           M.mavlink_cases)
    for name, module, cls, tgt, strat, gen in (
            ("imu_can", "archytas.contracts.imu_can", "ImuCanDecoder", T.ImuCanTarget,
             T.imu_can_cases,
             M.imu_can_cases),
            ("ubx", "archytas.contracts.ubx", "UbxDecoder", T.FrameDecoderTarget,
             lambda: T.mutated(T.ubx_corpus()), M.ubx_cases),
            ("rtcm3", "archytas.contracts.rtcm3", "RtcmDecoder", T.FrameDecoderTarget,
             lambda: T.mutated(T.rtcm_corpus()), M.rtcm_cases)):
        try:
            dec = getattr(importlib.import_module(module), cls)
        except (ImportError, AttributeError) as exc:
            print(f"{name:<18} SKIPPED: {exc}")
            continue
        yield name, (lambda d=dec, t=tgt: t(d)), strat, "__call__", gen


# ------------------------------------------------------------------ peak RSS

def reset_peak_rss() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")  # Linux >= 4.0: VmHWM := VmRSS
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ------------------------------------------------------------------ one decoder

class Crash(Exception):
    def __init__(self, phase: str, case, exc: BaseException):
        super().__init__(f"{phase}: {type(exc).__name__}: {exc}")
        self.phase, self.case, self.exc = phase, case, exc


def run_decoder(name, make, strat, meth, gen, n_mut: int, n_hyp: int, seed: int) -> dict:
    """Hypothesis then mutation, each on a fresh target (a stateful decoder -- the IMU's sample
    assembler, the MAVLink parser's buffer -- starts clean); the books are summed."""
    hyp, mut = make(), make()
    t0 = time.perf_counter()
    if n_hyp > 0:
        fn = getattr(hyp, meth)
        cfg = settings(max_examples=n_hyp, deadline=None, database=None, phases=[Phase.generate],
                       derandomize=True, suppress_health_check=list(HealthCheck))
        seen = []

        def body(x):
            seen[:] = [x]
            fn(x)

        try:
            given(strat())(cfg(body))()
        except Exception as exc:
            raise Crash("hypothesis", seen[0] if seen else None, exc) from exc
    t_hyp = time.perf_counter() - t0
    cases = gen(np.random.default_rng(np.random.SeedSequence([seed, sum(map(ord, name))])))
    fn = getattr(mut, meth)
    t1 = time.perf_counter()
    for _ in range(n_mut):
        c = next(cases)
        try:
            fn(c)
        except Exception as exc:
            raise Crash("mutation", c, exc) from exc
    t_mut = time.perf_counter() - t1
    rej = Counter(hyp.rejects()) + Counter(mut.rejects())
    n = hyp.cases + mut.cases
    accepted = int(hyp.accepted + mut.accepted)
    pending = int(getattr(hyp, "pending", 0) + getattr(mut, "pending", 0))
    assert accepted + pending + sum(rej.values()) == n, (name, accepted, pending, rej, n)
    return {
        "decoder": name,
        "cases": n,
        "hypothesis_cases": hyp.cases,
        "mutation_cases": mut.cases,
        "hypothesis_s": round(t_hyp, 2),
        "mutation_s": round(t_mut, 2),
        "wall_s": round(t_hyp + t_mut, 2),
        "mutation_cases_per_s": round(mut.cases / t_mut) if t_mut > 0 else 0,
        "cases_per_s": round(n / (t_hyp + t_mut)),
        "accepted": accepted,
        "pending": pending,
        "rejected": int(sum(rej.values())),
        "rejected_by_reason": dict(sorted(rej.items())),
        "not_frames": int(getattr(hyp, "not_frames", 0) + getattr(mut, "not_frames", 0)),
        "peak_rss_mb": round(peak_rss_mb(), 1),
    }


# ------------------------------------------------------------------ floods of the bounded queues

def _traced(fn) -> tuple[int, object]:
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    out = fn()
    grown = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    return grown, out


def floods(n: int) -> list[dict]:
    from archytas.contracts import faults as F
    from archytas.faults.board import FaultBoard
    from archytas.scenario import load_scenario

    sc = load_scenario("approach")
    rows = []

    # 1. FaultBoard command queue: a flood of valid commands, never advanced
    b = FaultBoard("imu_can", sc, max_pending=1024)
    cmd = F.encode_command(F.inject(F.validate_fault("imu_can", "spikes", 1.0, 1.0, {},
                                                     fault_id="flood")))
    grown, _ = _traced(lambda: [b.submit(cmd) for _ in range(n)])
    rows.append({"queue": "FaultBoard commands (max_pending 1024)", "fed": n, "held": b.pending,
                 "dropped": b.dropped, "peak_traced_kb": round(grown / 1024)})

    # 2. CAN link shim: every frame held (delayed CAN_MAX_DELAY_S, the maximum on a CAN target),
    #    max_held MAX_HELD (CAN_MAX_HOLD_S of 400 Hz frames)
    # 3. Zenoh link shim: every sample held likewise
    for fn, what in ((_flood_can_shim, "CAN shim held frames"), (_flood_zenoh_shim,
                                                                 "Zenoh link held samples")):
        try:
            rows.append(fn(sc, n))
        except (ImportError, AttributeError, TypeError) as exc:
            rows.append({"queue": what, "skipped": f"{type(exc).__name__}: {exc}"})

    # 4. the nav computer's LiveLoop queue (producer side; nobody consumes)
    try:
        rows.append(_flood_liveloop(n))  # fed 2 x its size, below
    except (ImportError, AttributeError, TypeError) as exc:
        rows.append({"queue": "nav LiveLoop queue", "skipped": f"{type(exc).__name__}: {exc}"})
    return rows


def _flood_can_shim(sc, n: int) -> dict:
    import can

    from archytas.contracts import faults as F
    from archytas.faults.board import FaultBoard
    from archytas.faults.can_link import FaultyCanSender

    class _Bus:
        def send(self, msg, timeout=None):
            pass

    board = FaultBoard("imu_can", sc)
    board.submit(
        F.encode_command(
            F.inject(
                F.validate_fault(
                    "can_bus", "delayed", 0.0, 0.0, {"delay_s": F.CAN_MAX_DELAY_S},
                    fault_id="flood"
                )
            )
        )
    )
    shim = FaultyCanSender(_Bus(), board, np.random.default_rng(1))
    msgs = [can.Message(arbitration_id=0x171, data=bytes(8), is_extended_id=False)
            for _ in range(256)]

    def go():
        for k in range(n):
            shim.send(msgs[k % 256], 1.0 + k * 1e-5)

    grown, _ = _traced(go)
    st = dict(shim.stats)
    return {
        "queue": f"CAN shim held frames (max_held {shim.max_held})",
        "fed": n,
        "held": len(shim._held),
        "dropped": st.get("dropped_hold_full", 0),
        "peak_traced_kb": round(grown / 1024),
        "stats": st,
    }


def _flood_zenoh_shim(sc, n: int) -> dict:
    from archytas.contracts import faults as F
    from archytas.faults.board import FaultBoard
    from archytas.faults.zenoh_link import FaultyPublisher

    class _Pub:
        def put(self, payload):
            pass

    board = FaultBoard("gps_receiver", sc)
    board.submit(F.encode_command(F.inject(F.validate_fault("gps_receiver", "delayed", 0.0, 0.0,
                                                            {"delay_s": 60.0}, fault_id="flood"))))
    shim = FaultyPublisher(_Pub(), board, np.random.default_rng(1))
    payload = bytes(200)

    def go():
        for k in range(n):
            shim.put(payload, 1.0 + k * 1e-5)

    grown, _ = _traced(go)
    st = dict(shim.stats)
    return {
        "queue": f"Zenoh link held samples (max_held {shim.max_held})",
        "fed": n,
        "held": len(shim._held),
        "dropped": st.get("dropped_hold_full", 0),
        "peak_traced_kb": round(grown / 1024),
        "stats": st,
    }


def _flood_liveloop(n: int) -> dict:
    import queue as q

    from nav_computer.live import LiveLoop

    class _NC:  # only what LiveLoop's constructor touches is needed for enqueue
        pass

    loop = LiveLoop.__new__(LiveLoop)
    LiveLoop_q = getattr(loop, "q", None)
    if LiveLoop_q is None:
        import inspect

        sig = inspect.signature(LiveLoop.__init__)
        qmax = sig.parameters.get("queue_max")
        maxsize = qmax.default if qmax is not None and qmax.default is not inspect._empty else 65536
        loop.q = q.Queue(maxsize=maxsize)
        loop.dropped = Counter()
    orig_put = loop.q.put
    # the 1 s wait, without the wait
    loop.q.put = lambda item, timeout=None: orig_put(item, block=False)

    n = max(n, 2 * loop.q.maxsize)

    def go():
        for _ in range(n):
            loop.enqueue("can", None)

    grown, _ = _traced(go)
    return {
        "queue": f"nav LiveLoop queue (maxsize {loop.q.maxsize})",
        "fed": n,
        "held": loop.q.qsize(),
        "dropped": int(loop.dropped["can"]),
        "peak_traced_kb": round(grown / 1024),
    }


# ------------------------------------------------------------------ main

def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=int, default=100_000, help="mutation cases per decoder")
    p.add_argument("--hyp-cases", type=int, default=2000, help="hypothesis cases per decoder")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--only", default="")
    p.add_argument("--no-flood", action="store_true")
    p.add_argument("--flood", type=int, default=100_000)
    p.add_argument("--crash-dir", default="fuzz-crashes")
    p.add_argument("--json", default="", help="also write the figures to this file")
    a = p.parse_args()
    only = {x for x in a.only.split(",") if x}
    rows, crashes = [], []
    print(f"seed {a.seed}: {a.hyp_cases} hypothesis + {a.cases} mutation cases per decoder",
          flush=True)
    for name, make, strat, meth, gen in _targets():
        if only and name not in only:
            continue
        reset_peak_rss()
        try:
            r = run_decoder(name, make, strat, meth, gen, a.cases, a.hyp_cases, a.seed)
        except Crash as c:
            d = Path(a.crash_dir)
            d.mkdir(parents=True, exist_ok=True)
            f = d / f"{name}-{c.phase}.repr"
            f.write_text(repr(c.case) + "\n")
            print(f"{name:<18} CRASH ({c}); input in {f}", flush=True)
            crashes.append(name)
            continue
        rows.append(r)
        print(f"{name:<18}{r['cases']:>9}{r['wall_s']:>8.1f} s{r['cases_per_s']:>8}/s  accepted "
              f"{r['accepted']}"
              f"{'  pending ' + str(r['pending']) if r['pending'] else ''}  rejected "
              f"{r['rejected']} "
              f"{r['rejected_by_reason']}  peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)
    print("\n| decoder | cases (hyp + mut) | wall s | cases/s | accepted | rejected (by reason) | "
          "peak RSS MB |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        reasons = ", ".join(f"{k} {v}" for k, v in r["rejected_by_reason"].items())
        pend = f" (+{r['pending']} pending)" if r["pending"] else ""
        print(f"| {r['decoder']} | {r['cases']} ({r['hypothesis_cases']} + {r['mutation_cases']}) "
              f"| {r['wall_s']} | "
              f"{r['cases_per_s']} | {r['accepted']}{pend} | {r['rejected']}: {reasons} | "
              f"{r['peak_rss_mb']:.0f} |")
    flood_rows = []
    if not a.no_flood:
        flood_rows = floods(a.flood)
        print("\n| bounded queue | fed | held | dropped | peak traced memory kB |")
        print("| --- | --- | --- | --- | --- |")
        for f in flood_rows:
            if "skipped" in f:
                print(f"| {f['queue']} | skipped: {f['skipped']} | | | |")
            else:
                print(f"| {f['queue']} | {f['fed']} | {f['held']} | {f['dropped']} | "
                      f"{f['peak_traced_kb']} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"seed": a.seed, "decoders": rows, "floods": flood_rows,
                                            "crashes": crashes}, indent=1))
    if crashes:
        print(f"\nCRASHES: {', '.join(crashes)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
