"""Parameters of the navigation computer, readable and settable through the MAVLink parameter
protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE).

Two groups, one table:
- ``NavParams``: the node's own (fusion horizon, DGPS age limit, output rate, ...), ``NAV_*``.
- every scalar field of ``nav_computer.estimators.EstimatorConfig`` (``param_table``), under a
  MAVLink id of at most 16 characters made from the field name (unit suffixes dropped, upper case,
  see ``mavlink_id``).  Tuple fields (lever arm, explicit eq. 4.9 diagonal) are not exposed.

Values travel as MAVLink ``float`` with C-cast encoding for integers (MAV_PARAM_TYPE_INT32,
ArduPilot's convention) and booleans as UINT8 0/1.  Setting a parameter validates its range and
returns the value actually applied; setting one changes the run, so a run whose parameters were
changed over MAVLink is no longer reproducible by replay (the node logs every change).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from nav_computer.estimators import EstimatorConfig

# MAV_PARAM_TYPE values (MAVLink common.xml)
MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
PARAM_ID_LEN = 16

_UNIT_TOKENS = {
    "m", "s", "mps", "mps2", "radps", "rad", "rthz", "rths", "m2", "m2ps3", "m2ps5", "per",
    "hz", "deg", "dbhz",
}


@dataclass(frozen=True)
class NavParams:
    """The node's own parameters (defaults from the scenario's ``[nav]`` table where it has
    them)."""

    horizon_delay_s: float = 0.2  # fusion horizon behind the newest IMU sample (horizon.py)
    dgps_max_age_s: float = 20.0  # corrections older than this -> standalone (10-30 s, USCG DGPS)
    output_rate_hz: float = 50.0  # nav CSV rows, GLOBAL_POSITION_INT, ATTITUDE (sim time)
    base_latency_s: float = 0.0  # base observations become usable at epoch time + this
    use_dgps: bool = True  # False forces standalone GPS (broadcast atmosphere models)
    elev_mask_deg: float = 5.0  # satellites below are not given to the estimator
    standalone_sigma_m: float = 5.0  # added (rss) to a standalone pseudorange's 1-sigma
    dgps_sigma_m: float = 0.0  # added (rss) to a DGPS-corrected pseudorange's modelled 1-sigma
    # MAVLink link (nav_computer.mavlink): MAV_CMD_INJECT_FAILURE is DENIED unless this is set
    # (PX4's SYS_FAILURE_EN; setting it is itself a signed PARAM_SET)
    failure_inject_enabled: bool = False


NAV_IDS: dict[str, str] = {
    "horizon_delay_s": "NAV_HORIZON_S",
    "dgps_max_age_s": "NAV_DGPS_MAXAGE",
    "output_rate_hz": "NAV_OUT_RATE_HZ",
    "base_latency_s": "NAV_BASE_LAT_S",
    "use_dgps": "NAV_USE_DGPS",
    "elev_mask_deg": "NAV_ELEV_MASK",
    "standalone_sigma_m": "NAV_SA_SIG_M",
    "dgps_sigma_m": "NAV_DGPS_SIG_M",
    "failure_inject_enabled": "SYS_FAILURE_EN",
}
# (lo, hi) accepted by PARAM_SET, per NavParams field
NAV_RANGES: dict[str, tuple[float, float]] = {
    "horizon_delay_s": (0.0, 2.0),
    "dgps_max_age_s": (1.0, 600.0),
    "output_rate_hz": (1.0, 400.0),
    "base_latency_s": (0.0, 10.0),
    "use_dgps": (0.0, 1.0),
    "elev_mask_deg": (0.0, 60.0),
    "standalone_sigma_m": (0.0, 1000.0),
    "dgps_sigma_m": (0.0, 1000.0),
    "failure_inject_enabled": (0.0, 1.0),
}


def mavlink_id(field_name: str, taken: set[str]) -> str:
    """A MAVLink param id (<= 16 chars) for an EstimatorConfig field: unit tokens dropped,
    upper case, truncated; a numeric suffix resolves a collision."""
    words = [w for w in field_name.split("_") if w and w not in _UNIT_TOKENS] or [field_name]
    base = "_".join(words).upper()[:PARAM_ID_LEN].rstrip("_")
    pid, k = base, 1
    while pid in taken:
        suffix = str(k)
        pid = base[: PARAM_ID_LEN - len(suffix)] + suffix
        k += 1
    return pid


@dataclass(frozen=True)
class ParamSpec:
    param_id: str
    owner: str  # "nav" | "est"
    field: str
    kind: type  # float | int | bool

    @property
    def mav_type(self) -> int:
        if self.kind is bool:
            return MAV_PARAM_TYPE_UINT8
        if self.kind is int:
            return MAV_PARAM_TYPE_INT32
        return MAV_PARAM_TYPE_REAL32


def _scalar_kind(v: Any) -> type | None:
    if isinstance(v, bool):
        return bool
    if isinstance(v, int):
        return int
    if isinstance(v, float):
        return float
    return None


class ParamStore:
    """The current parameter values; ``set`` validates and returns the applied value."""

    def __init__(self, nav: NavParams, est: EstimatorConfig):
        self.nav = nav
        self.est = est
        specs: list[ParamSpec] = []
        taken: set[str] = set()
        for f in fields(NavParams):
            pid = NAV_IDS[f.name]
            taken.add(pid)
            specs.append(ParamSpec(pid, "nav", f.name, _scalar_kind(getattr(nav, f.name)) or float))
        for f in fields(EstimatorConfig):
            kind = _scalar_kind(getattr(est, f.name))
            if kind is None:
                continue  # tuples / None: not a MAVLink scalar
            pid = mavlink_id(f.name, taken)
            taken.add(pid)
            specs.append(ParamSpec(pid, "est", f.name, kind))
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self._by_id = {s.param_id: s for s in specs}
        self.changes: list[tuple[str, float]] = []

    def __len__(self) -> int:
        return len(self.specs)

    def ids(self) -> list[str]:
        return [s.param_id for s in self.specs]

    def spec(self, param_id: str) -> ParamSpec:
        try:
            return self._by_id[param_id]
        except KeyError:
            raise KeyError(f"unknown parameter {param_id!r}") from None

    def index(self, param_id: str) -> int:
        return self.specs.index(self.spec(param_id))

    def get(self, param_id: str) -> float:
        s = self.spec(param_id)
        v = getattr(self.nav if s.owner == "nav" else self.est, s.field)
        return float(v)

    def set(self, param_id: str, value: float) -> float:
        """Validate and apply; returns the value now in force.  Raises ValueError if refused."""
        s = self.spec(param_id)
        if not math.isfinite(value):
            raise ValueError(f"{param_id}: value {value!r} is not finite")
        if s.kind is bool:
            new: Any = bool(round(value))
        elif s.kind is int:
            new = int(round(value))
        else:
            new = float(value)
        if s.owner == "nav":
            lo, hi = NAV_RANGES[s.field]
            if not lo <= float(new) <= hi:
                raise ValueError(f"{param_id} = {value} out of range [{lo}, {hi}]")
            self.nav = replace(self.nav, **{s.field: new})
        else:
            if s.kind in (int, float) and float(new) < 0:
                raise ValueError(f"{param_id} = {value} must be >= 0")
            self.est = replace(self.est, **{s.field: new})
        self.changes.append((param_id, float(new)))
        return float(new)
