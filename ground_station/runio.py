"""Reading a run folder for the evaluation: scenario, truth.csv, nav_<est>.csv,
innovations_<est>.csv, and the GNSS wires (rover.ubx, base.rtcm3) decoded with pyubx2/pyrtcm.

Everything comes back as numpy arrays keyed by column name; missing optional files give None.
"""

from __future__ import annotations

import csv
import functools
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from archytas import frames, wirelog
from archytas.contracts import nav_csv
from archytas.contracts.integrity import DEFAULT_OPERATION
from archytas.gpstime import SECONDS_PER_WEEK
from archytas.scenario import Runway, Scenario, load_scenario

NAV_COLUMNS = list(nav_csv.NAV_COLUMNS)  # the contract (archytas/contracts/nav_csv.py)
STRING_COLUMNS = {"flags", "source"}


@dataclass(frozen=True)
class Geometry:
    """What the evaluation needs of the scenario: tangent-plane origin and the runway."""

    origin_lat_rad: float
    origin_lon_rad: float
    origin_alt_m: float
    kind: str  # flight-plan kind: half-doublet | approach
    runway: Runway | None
    glide_path_deg: float
    start_gps_s: float
    operation: str = DEFAULT_OPERATION  # [nav] operation: the alert limits of the integrity

    @classmethod
    def from_scenario(cls, sc: Scenario) -> Geometry:
        return cls(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m, sc.flight_plan.kind,
                   sc.flight_plan.runway, sc.flight_plan.glide_path_deg, sc.time.start_gps.seconds,
                   sc.nav.operation)

    @functools.cached_property
    def _enu(self) -> tuple[np.ndarray, np.ndarray]:
        """The tangent plane's origin (ECEF) and ECEF->ENU rotation (transposed), computed once:
        the live monitor converts every truth sample (200 Hz)."""
        return (frames.geodetic_to_ecef(self.origin_lat_rad, self.origin_lon_rad,
                                        self.origin_alt_m),
                frames.ecef_to_enu_matrix(self.origin_lat_rad, self.origin_lon_rad).T)

    def ecef_to_enu(self, pos_ecef_m: np.ndarray) -> np.ndarray:
        """``frames.ecef_to_enu`` about the origin, the same operations on the same values."""
        origin, rot_t = self._enu
        return (np.asarray(pos_ecef_m, dtype=float) - origin) @ rot_t

    def geodetic_to_enu(self, lat_rad, lon_rad, alt_m) -> np.ndarray:
        return self.ecef_to_enu(frames.geodetic_to_ecef(lat_rad, lon_rad, alt_m))

    def runway_frame(self, enu_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(distance before the threshold along the approach, cross-track right of the
        centreline, height above the threshold), metres; None without a runway."""
        rw = self.runway
        if rw is None:
            return None
        d = np.asarray(enu_m, float) - self._threshold_enu
        hdg = math.radians(rw.heading_true_deg)
        along = d[:, 0] * math.sin(hdg) + d[:, 1] * math.cos(hdg)  # along the landing direction
        cross = d[:, 0] * math.cos(hdg) - d[:, 1] * math.sin(hdg)  # right of the centreline
        return -along, cross, d[:, 2]

    @functools.cached_property
    def _threshold_enu(self) -> np.ndarray:
        """The runway threshold in the tangent plane, computed once (the live monitor places
        every GLOBAL_POSITION_INT against it, 50 Hz)."""
        rw = self.runway
        assert rw is not None  # noqa: S101 -- callers return None without a runway first
        return self.geodetic_to_enu(math.radians(rw.threshold_lat_deg),
                                    math.radians(rw.threshold_lon_deg), rw.threshold_alt_m)

    def runway_outline_enu(self) -> np.ndarray | None:
        rw = self.runway
        if rw is None:
            return None
        thr = self._threshold_enu
        hdg = math.radians(rw.heading_true_deg)
        u = np.array([math.sin(hdg), math.cos(hdg)])
        r = np.array([math.cos(hdg), -math.sin(hdg)])
        w = rw.width_m / 2
        pts = [thr[:2] - w * r, thr[:2] + w * r, thr[:2] + w * r + rw.length_m * u,
               thr[:2] - w * r + rw.length_m * u, thr[:2] - w * r]
        return np.array(pts)


def load_geometry(run_dir: Path) -> Geometry:
    return Geometry.from_scenario(load_scenario(str(Path(run_dir) / "scenario.toml")))


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    """A CSV as columns: numbers as float arrays (empty -> nan), ``flags``/``source`` as str."""
    with open(path, newline="") as f:
        rd = csv.reader(f)
        try:
            header = [h.strip() for h in next(rd)]
        except StopIteration:
            return {}
        rows = [r for r in rd if r]
    cols: dict[str, np.ndarray] = {}
    for k, name in enumerate(header):
        vals = [r[k] if k < len(r) else "" for r in rows]
        if name in STRING_COLUMNS:
            cols[name] = np.array(vals, dtype=object)
            continue
        try:
            cols[name] = np.array([float(v) if v not in ("", "nan") else np.nan for v in vals])
        except ValueError:
            low = [v.lower() for v in vals]
            if set(low) <= {"true", "false", ""}:
                cols[name] = np.array([v == "true" for v in low], dtype=float)
            else:
                cols[name] = np.array(vals, dtype=object)
    return cols


@dataclass(frozen=True)
class TruthTrack:
    gps_s: np.ndarray
    pos_enu_m: np.ndarray  # body reference point, scenario tangent plane
    on_ground: np.ndarray  # bool


def load_truth(run_dir: Path, geo: Geometry) -> TruthTrack:
    c = read_csv_columns(Path(run_dir) / "truth.csv")
    gps_s = c["gps_week"] * SECONDS_PER_WEEK + c["gps_tow_s"]
    if all(f"pos_ecef_m_{a}" in c for a in "xyz"):
        ecef = np.column_stack([c[f"pos_ecef_m_{a}"] for a in "xyz"])
    else:
        ecef = frames.geodetic_to_ecef(c["lat_rad"], c["lon_rad"], c["alt_m"])
    on_ground = c.get("on_ground", np.zeros(len(gps_s))) > 0.5
    order = np.argsort(gps_s, kind="stable")
    return TruthTrack(gps_s[order], geo.ecef_to_enu(ecef)[order], on_ground[order])


def nav_files(run_dir: Path) -> dict[str, Path]:
    return {p.stem[len("nav_"):]: p for p in sorted(Path(run_dir).glob("nav_*.csv"))}


def nav_enu(c: dict[str, np.ndarray], geo: Geometry) -> np.ndarray:
    """The nav csv's ENU columns, or its geodetic ones converted when ENU is absent."""
    if all(k in c for k in ("e_m", "n_m", "u_m")):
        enu = np.column_stack([c["e_m"], c["n_m"], c["u_m"]])
        if np.isfinite(enu).all():
            return enu
    return geo.geodetic_to_enu(np.radians(c["lat_deg"]), np.radians(c["lon_deg"]), c["alt_m"])


def interp_truth(truth: TruthTrack, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Truth ENU linearly interpolated at ``t_s``; mask of times inside the truth span."""
    t = np.asarray(t_s, float)
    inside = (t >= truth.gps_s[0]) & (t <= truth.gps_s[-1])
    out = np.column_stack([np.interp(t, truth.gps_s, truth.pos_enu_m[:, k]) for k in range(3)])
    return out, inside


# ---------------------------------------------------------------- GNSS wires


def _tow_to_gps_s(tow_s: float, start_gps_s: float) -> float:
    """Time of week -> GPS seconds, taking the week from the scenario start (rollover safe)."""
    week0 = math.floor(start_gps_s / SECONDS_PER_WEEK)
    t = week0 * SECONDS_PER_WEEK + tow_s
    if t < start_gps_s - SECONDS_PER_WEEK / 2:
        t += SECONDS_PER_WEEK
    return t


def gnss_from_ubx(path: Path, start_gps_s: float) -> dict | None:
    """Satellites in view / used and DOP over time from the rover's UBX (NAV-SAT, NAV-DOP,
    NAV-PVT, RXM-RAWX as pyubx2 decodes them)."""
    if not Path(path).exists():
        return None
    try:
        from pyubx2 import UBXReader
    except ImportError:  # pragma: no cover - pyubx2 is a dependency
        return None
    stats = wirelog.ReadStats()
    kinds: Counter = Counter()
    sat: dict[float, dict] = {}

    def rec(t: float) -> dict:
        return sat.setdefault(round(t, 3), {})

    for raw in wirelog.iter_ubx_frames(path, errors="skip", stats=stats):
        try:
            m = UBXReader.parse(raw)
        except Exception:  # noqa: BLE001 - a frame pyubx2 cannot decode is counted, not fatal
            kinds["undecodable"] += 1
            continue
        ident = m.identity
        kinds[ident] += 1
        if ident == "NAV-SAT":
            n = int(getattr(m, "numSvs", 0))
            used = sum(int(getattr(m, f"svUsed_{k:02d}", 0) or 0) for k in range(1, n + 1))
            r = rec(_tow_to_gps_s(m.iTOW / 1000.0, start_gps_s))
            r["in_view"], r["used"] = n, used
        elif ident == "NAV-DOP":
            r = rec(_tow_to_gps_s(m.iTOW / 1000.0, start_gps_s))
            for f in ("gDOP", "pDOP", "hDOP", "vDOP"):
                r[f] = float(getattr(m, f))
        elif ident == "NAV-PVT":
            r = rec(_tow_to_gps_s(m.iTOW / 1000.0, start_gps_s))
            r.setdefault("used", int(m.numSV))
            r.setdefault("pDOP", float(m.pDOP))
        elif ident == "RXM-RAWX":
            r = rec(_tow_to_gps_s(float(m.rcvTow), start_gps_s))
            r.setdefault("in_view", int(m.numMeas))
    if not sat:
        return {"frames": dict(kinds), "bad_frames": stats.bad_frames, "series": None}
    ts = sorted(sat)

    def col(name: str) -> list[float]:
        return [float(sat[t].get(name, np.nan)) for t in ts]

    series = {"gps_s": ts, "in_view": col("in_view"), "used": col("used"), "pDOP": col("pDOP"),
              "hDOP": col("hDOP"), "vDOP": col("vDOP")}
    return {"frames": dict(kinds), "bad_frames": stats.bad_frames, "series": series}


def rtcm_summary(path: Path) -> dict | None:
    """Message counts per type in the base station's RTCM 3 stream (decoded by pyrtcm)."""
    if not Path(path).exists():
        return None
    from pyrtcm import RTCMReader

    stats = wirelog.ReadStats()
    kinds: Counter = Counter()
    for raw in wirelog.iter_rtcm_frames(path, errors="skip", stats=stats):
        try:
            kinds[str(RTCMReader.parse(raw).identity)] += 1
        except Exception:  # noqa: BLE001
            kinds["undecodable"] += 1
    return {"frames": dict(kinds), "bad_frames": stats.bad_frames}
