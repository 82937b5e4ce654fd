"""What a campaign runs: cells (scenario variants) x seeds, resolved and validated before anything
is submitted (``build_plan``).

A cell is the scenario file with some keys set.  Keys are dotted paths into the scenario's TOML
(``duration_s``, ``gnss.correction_latency_s``, ``faults.0.params.rate_mps``; an integer part
indexes an array); values are TOML values (``0.5``, ``"tactical"``, ``[]``,
``[{target = "gps_receiver", type = "sat_clock_ramp", ...}]``).  Three sources, in this order:

- ``set``: fixed for every cell (``--set KEY=VALUE``);
- ``grid``: every combination of the listed values (``--sweep KEY=V1,V2,...``);
- ``random``: ``samples`` draws per grid point from ``uniform(LO, HI)``, ``loguniform(LO, HI)``,
  ``integers(LO, HI)`` (inclusive) or ``choice(A, B, ...)`` with the generator seeded by
  ``sample_seed`` (``--random KEY=uniform:LO,HI --samples N``).

A sweep file (``--sweep-file FILE.toml``) holds the same (see ``docs/campaigns.md``)::

    seeds = 3                # runs per cell (seeds base, base + 1, ...)
    base_seed = 7            # default: the scenario's seed
    samples = 4              # random draws per grid point
    sample_seed = 1
    [set]
    duration_s = 60.0
    "nav.replays" = []
    [grid]
    "faults.0.params.rate_mps" = [0.1, 0.5, 1.0]
    [random]
    "faults.0.start_s" = {uniform = [10.0, 30.0]}

Every cell's scenario is parsed by ``archytas.scenario.parse_scenario`` (unknown keys, bad values)
and its fault timeline validated (``timeline_from_scenario``) here, so a bad scenario, key or
value is refused with the key named before a cluster is even started.  Every cell runs the same
seeds (common random numbers: cells differ by their parameters, not by their noise draws).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from archytas.scenario import (
    ENV_KEYS,
    ConfigError,
    apply_overrides,
    dump_scenario_toml,
    parse_scenario,
    scenario_path,
)

DISTRIBUTIONS = ("uniform", "loguniform", "integers", "choice")
MAX_TASKS = 100_000
SWEEP_FILE_KEYS = ("seeds", "base_seed", "samples", "sample_seed", "set", "grid", "random")


@dataclass(frozen=True)
class Cell:
    """One scenario variant: its index, the swept values (key -> value) and the resolved
    scenario TOML every seed of the cell runs (seed and mode set per run)."""

    index: int
    params: dict[str, Any]
    scenario_toml: str
    name: str


@dataclass(frozen=True)
class Task:
    """One run: a cell and a seed; ``run_name`` is its run folder's name in the campaign."""

    cell: Cell
    seed: int
    index: int  # position in the campaign (ports and CAN group derive from it)

    @property
    def run_name(self) -> str:
        return f"{self.cell.name}-s{self.seed}"

    @property
    def key(self) -> str:
        return f"archytas-run-{self.run_name}"


@dataclass(frozen=True)
class Plan:
    scenario: str
    seeds: tuple[int, ...]
    cells: tuple[Cell, ...]
    swept: tuple[str, ...]  # keys that vary between cells (table columns p.<key>)
    overrides: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)

    @property
    def tasks(self) -> list[Task]:
        out = []
        for c in self.cells:
            for s in self.seeds:
                out.append(Task(c, s, len(out)))
        return out

    @property
    def fingerprint(self) -> str:
        """Same plan, same fingerprint: what a resumed campaign must match."""
        h = hashlib.sha256()
        h.update(json.dumps([self.seeds, self.swept], default=str).encode())
        for c in self.cells:
            h.update(json.dumps(c.params, sort_keys=True, default=str).encode())
            h.update(c.scenario_toml.encode())
        return h.hexdigest()[:16]

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "seeds": list(self.seeds), "swept": list(self.swept),
                "overrides": self.overrides, "sweep": self.sweep, "fingerprint": self.fingerprint,
                "cells": [{"index": c.index, "name": c.name, "params": c.params}
                          for c in self.cells]}


# ------------------------------------------------------------------ parsing the command line


def parse_value(text: str, key: str) -> Any:
    """One TOML value (``0.5``, ``true``, ``"x"``, ``[]``, ``{a = 1}``); a bare word that is not
    TOML is taken as a string (``tactical``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if text and all(ch.isalnum() or ch in "-_." for ch in text):
            return text
        raise ConfigError(f"{key} = {text!r} is not a TOML value") from None


def parse_values(text: str, key: str) -> list[Any]:
    """``V1,V2,...`` as TOML values (commas inside brackets or quotes belong to the value)."""
    try:
        vals = tomllib.loads(f"v = [{text}]")["v"]
    except tomllib.TOMLDecodeError:
        vals = [parse_value(t.strip(), key) for t in text.split(",")]
    if not vals:
        raise ConfigError(f"--sweep {key}: no values")
    return list(vals)


def split_assignment(text: str, flag: str) -> tuple[str, str]:
    key, eq, rhs = text.partition("=")
    if not eq or not key.strip() or not rhs.strip():
        raise ConfigError(f"{flag} {text!r}: expected KEY=VALUE(S)")
    return key.strip(), rhs.strip()


def parse_distribution(text: str, key: str) -> dict[str, list]:
    """``uniform:LO,HI`` (the command line) -> ``{"uniform": [LO, HI]}`` (the sweep file)."""
    name, colon, args = text.partition(":")
    if not colon:
        raise ConfigError(f"--random {key}={text!r}: expected DIST:ARGS, DIST one of "
                          f"{', '.join(DISTRIBUTIONS)}")
    return {name.strip(): parse_values(args, key)}


def sweep_from_args(sets: list[str], sweeps: list[str], randoms: list[str],
                    samples: int | None, sample_seed: int | None) -> dict[str, Any]:
    sweep: dict[str, Any] = {"set": {}, "grid": {}, "random": {}}
    for s in sets:
        k, v = split_assignment(s, "--set")
        sweep["set"][k] = parse_value(v, k)
    for s in sweeps:
        k, v = split_assignment(s, "--sweep")
        sweep["grid"][k] = parse_values(v, k)
    for s in randoms:
        k, v = split_assignment(s, "--random")
        sweep["random"][k] = parse_distribution(v, k)
    if samples is not None:
        sweep["samples"] = samples
    if sample_seed is not None:
        sweep["sample_seed"] = sample_seed
    return sweep


def load_sweep_file(path: Path) -> dict[str, Any]:
    try:
        d = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"--sweep-file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--sweep-file {path}: not valid TOML: {exc}") from None
    unknown = sorted(set(d) - set(SWEEP_FILE_KEYS))
    if unknown:
        raise ConfigError(f"--sweep-file {path}: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(SWEEP_FILE_KEYS)}")
    return d


def merge_sweeps(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """``b`` (the command line) over ``a`` (the sweep file)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in a.items()}
    for k, v in b.items():
        if isinstance(v, dict):
            out.setdefault(k, {}).update(v)
        elif v is not None:
            out[k] = v
    return out


# ------------------------------------------------------------------ keys into the scenario


def set_key(raw: dict, key: str, value: Any) -> None:
    """Set a dotted path in a raw scenario dict; every part but the last must exist (an integer
    part indexes an array), so a misspelt section is refused rather than silently added."""
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"key {key!r}: empty part")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(f"key {key!r}: {where} is not an index of an array of "
                                  f"{len(node)}")
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node:
                if i == len(parts) - 2 and part == "params":
                    node[part] = {}  # a fault without params gets its table
                else:
                    raise ConfigError(f"key {key!r}: the scenario has no {where!r} (keys there: "
                                      f"{', '.join(sorted(node)) or 'none'})")
            node = node[part]
        else:
            raise ConfigError(f"key {key!r}: {where} is a value, not a table or array")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(f"key {key!r}: {last} is not an index of an array of {len(node)}")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ConfigError(f"key {key!r}: its parent is a value, not a table")


def _draw(rng: np.random.Generator, key: str, spec: Any) -> Any:
    if not (isinstance(spec, dict) and len(spec) == 1):
        raise ConfigError(f"random {key!r}: expected one of {', '.join(DISTRIBUTIONS)} with its "
                          "arguments, e.g. {uniform = [0.1, 1.0]}")
    (name, args), = spec.items()
    if name not in DISTRIBUTIONS:
        raise ConfigError(f"random {key!r}: unknown distribution {name!r}; allowed: "
                          f"{', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        raise ConfigError(f"random {key!r}: {name} needs a list of arguments")
    if name == "choice":
        return args[int(rng.integers(len(args)))]
    nums = [a for a in args if isinstance(a, (int, float)) and not isinstance(a, bool)]
    if len(args) != 2 or len(nums) != 2 or not all(math.isfinite(a) for a in nums):
        raise ConfigError(f"random {key!r}: {name} needs [LO, HI] (numbers), got {args!r}")
    lo, hi = nums
    if hi < lo:
        raise ConfigError(f"random {key!r}: {name}: HI {hi} < LO {lo}")
    if name == "uniform":
        return float(rng.uniform(lo, hi))
    if name == "loguniform":
        if lo <= 0:
            raise ConfigError(f"random {key!r}: loguniform needs LO > 0, got {lo}")
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if not (float(lo).is_integer() and float(hi).is_integer()):
        raise ConfigError(f"random {key!r}: integers needs integer bounds, got {args!r}")
    return int(rng.integers(int(lo), int(hi) + 1))


def _cell_params(sweep: dict[str, Any]) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    grid = sweep.get("grid") or {}
    rnd = sweep.get("random") or {}
    for name, table in (("grid", grid), ("random", rnd), ("set", sweep.get("set") or {})):
        if not isinstance(table, dict):
            raise ConfigError(f"sweep {name} must be a table of KEY = ...")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"grid {k!r}: expected a non-empty list of values, got {vals!r}")
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            raise ConfigError(f"grid {k!r}: repeated values {vals!r}")
    both = sorted(set(grid) & set(rnd))
    if both:
        raise ConfigError(f"key(s) {', '.join(both)} both in grid and random")
    samples = sweep.get("samples", 1 if rnd else None)
    if rnd and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
        raise ConfigError(f"samples = {samples!r}: a random sweep needs samples >= 1")
    if samples is not None and not rnd:
        raise ConfigError("samples given without any random key (--random / [random])")
    sample_seed = sweep.get("sample_seed", 0)
    if isinstance(sample_seed, bool) or not isinstance(sample_seed, int) or sample_seed < 0:
        raise ConfigError(f"sample_seed = {sample_seed!r} must be a non-negative integer")
    rng = np.random.default_rng(sample_seed)
    keys = list(grid)
    combos = [dict(zip(keys, c, strict=True)) for c in itertools.product(*grid.values())]
    cells = []
    for combo in combos:
        for _ in range(samples or 1):
            p = dict(combo)
            for k, spec in rnd.items():
                p[k] = _draw(rng, k, spec)
            cells.append(p)
    return cells, tuple(keys) + tuple(rnd)


def _seeds(sweep: dict[str, Any], runs: int | None, base: int | None, scenario_seed: int) -> list:
    n = runs if runs is not None else sweep.get("seeds")
    if n is None:
        raise ConfigError("how many seeds: --runs N (or seeds = N in the sweep file)")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"runs/seeds = {n!r} must be an integer >= 1")
    b = base if base is not None else sweep.get("base_seed", scenario_seed)
    if isinstance(b, bool) or not isinstance(b, int) or b < 0:
        raise ConfigError(f"base seed = {b!r} must be a non-negative integer")
    return [b + i for i in range(n)]


def build_plan(scenario: str, runs: int | None = None, overrides: dict[str, Any] | None = None,
               sweep: dict[str, Any] | None = None) -> Plan:
    """Resolve and validate every cell; raises ConfigError naming the bad key or value.

    ``overrides`` are the launcher's (``ENV_KEYS`` names: ``seed`` is the base seed,
    ``duration_s``, ``gnss.profile``, ...), applied to every cell after the sweep's keys."""
    sweep = dict(sweep or {})
    unknown = sorted(set(sweep) - set(SWEEP_FILE_KEYS))
    if unknown:
        raise ConfigError(f"sweep: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(SWEEP_FILE_KEYS)}")
    ov = {k: v for k, v in dict(overrides or {}).items() if v is not None}
    bad = sorted(set(ov) - set(ENV_KEYS))
    if bad:
        raise ConfigError(f"unknown override(s) {', '.join(bad)}; allowed: {', '.join(ENV_KEYS)}")
    base = ov.pop("seed", None)
    if base is not None:
        try:
            base = int(base)
        except (TypeError, ValueError):
            raise ConfigError(f"seed = {base!r} must be a non-negative integer") from None
    path = scenario_path(scenario)
    try:
        raw0 = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path.name}: not valid TOML: {exc}") from None
    from archytas.contracts.faults import timeline_from_scenario

    sc0 = parse_scenario(raw0, str(path))
    seeds = _seeds(sweep, runs, base, sc0.seed)
    fixed = sweep.get("set") or {}
    params_list, swept = _cell_params(sweep)
    if "mode" not in fixed and not any("mode" in p for p in params_list):
        # fast (lockstep) unless the campaign says otherwise: ``--set mode=realtime`` measures
        # realtime runs (the worker no longer forces fast over it)
        ov.setdefault("mode", "fast")
    if len(params_list) * len(seeds) > MAX_TASKS:
        raise ConfigError(f"{len(params_list)} cells x {len(seeds)} seeds is more than "
                          f"{MAX_TASKS} runs")
    cells = []
    for i, params in enumerate(params_list):
        raw = copy.deepcopy(raw0)
        for k, v in list(fixed.items()) + list(params.items()):
            set_key(raw, k, v)
        where = f"cell {i} ({_describe(params) or 'no swept keys'})"
        try:
            sc = apply_overrides(parse_scenario(raw, str(path)), ov)
            timeline_from_scenario(sc.faults)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        header = f"campaign cell {i} of {sc.name}: {_describe(params) or 'base scenario'}"
        name = "run" if not swept else f"c{i:03d}"
        cells.append(Cell(i, params, dump_scenario_toml(sc, header), name))
    return Plan(scenario=str(scenario), seeds=tuple(seeds), cells=tuple(cells), swept=swept,
                overrides={**ov, **({"seed": base} if base is not None else {})},
                sweep=sweep)


def _describe(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={_short(v)}" for k, v in params.items())


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return json.dumps(v) if not isinstance(v, str) else v
