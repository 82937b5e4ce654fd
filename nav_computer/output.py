"""The nav computer's run-folder outputs: ``nav_<estimator>.csv`` and ``innovations_<estimator>.csv``.

``nav_<estimator>.csv`` (columns: ``archytas.contracts.nav_csv``, the evaluation reads them):
the estimator's solution at the fusion horizon, one row per output-grid IMU sample; ENU relative
to the scenario origin; ``gps_s`` = GPS seconds; the
protection levels (``nav_computer.integrity``; ``inf`` = not available); flags joined by ``|``
(sorted), last.

``innovations_<estimator>.csv``: one row per ``InnovationRecord`` (PX4 EKF2's aid-source habit).

Numbers are written with fixed formats so that identical runs give byte-identical files.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from archytas.contracts.nav_csv import INNOVATION_COLUMNS, NAV_COLUMNS
from archytas.frames import WGS84_A_M, WGS84_E2, TangentPlane
from archytas.runio import describe_os_error
from nav_computer.types import InnovationRecord, NavSolution


def nav_csv_path(run_dir: Path, estimator: str) -> Path:
    return Path(run_dir) / f"nav_{estimator}.csv"


def innovations_csv_path(run_dir: Path, estimator: str) -> Path:
    return Path(run_dir) / f"innovations_{estimator}.csv"


def _f(x: float, fmt: str) -> str:
    return format(float(x), fmt) if math.isfinite(float(x)) else "nan"


def ecef_to_geodetic_scalar(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """``archytas.frames.ecef_to_geodetic`` on floats (math instead of numpy: ~20x cheaper for
    one point): seed eq. 2.5 longitude, eq. 2.9 start, eq. 2.7 iterated 8 times, eq. 2.10
    height in its pole-safe form.  tests/nav_process/test_output_fast.py checks it against the
    numpy version to 1e-12 rad / 1e-6 m."""
    e2, a = WGS84_E2, WGS84_A_M
    lon = math.atan2(y_m, x_m)  # eq. 2.5
    rho = math.hypot(x_m, y_m)
    lat = math.atan2(z_m, rho * (1.0 - e2))  # eq. 2.9
    for _ in range(8):  # eq. 2.7 iterated
        s = math.sin(lat)
        n = a / math.sqrt(1.0 - e2 * s * s)  # eq. 2.3
        lat = math.atan2(z_m + e2 * n * s, rho)
    s = math.sin(lat)
    n = a / math.sqrt(1.0 - e2 * s * s)
    return lat, lon, rho * math.cos(lat) + z_m * s - a * a / n  # eq. 2.10


_NAV_FORMATS = (".6f", ".9f", ".9f", ".4f", ".4f", ".4f", ".4f", ".4f", ".4f", ".4f", ".6f", ".6f",
                ".6f", ".4f", ".4f", ".4f", ".6f", ".6f", ".6f")
_NAV_ROW_FORMAT = ",".join("%" + f for f in _NAV_FORMATS) + ","


def _pl(x: float) -> str:
    x = float(x)
    if math.isfinite(x):
        return format(x, ".3f")
    return "inf" if x > 0 else "nan"


def pl_cells(pl) -> str:
    """The protection-level columns of a row (``PL_COLUMNS``), from a
    ``nav_computer.integrity.ProtectionLevels`` (None: not computed, ``nan``)."""
    if pl is None:
        return ",".join(["nan"] * 6)
    return ",".join(map(_pl, (pl.hpl_m, pl.vpl_m, pl.snapshot.hpl_m, pl.snapshot.vpl_m,
                              pl.filter.hpl_m, pl.filter.vpl_m)))


def nav_row(sol: NavSolution, plane: TangentPlane, flags: frozenset[str] | set[str],
            pl=None) -> str:
    pos = np.asarray(sol.pos_ecef_m, float)
    lat, lon, alt = ecef_to_geodetic_scalar(*pos.tolist())
    enu = (plane.r_enu_ecef @ (pos - plane.origin_ecef_m)).tolist()  # eq. 2.12
    v = (plane.r_enu_ecef @ np.asarray(sol.vel_ecef_mps, float)).tolist()
    p = np.asarray(sol.pos_cov_enu_m2, float)
    pc = p.tolist()
    # sqrt(clip(diag, 0)): negative -> 0, NaN stays NaN (written "nan")
    sig = [math.sqrt(x) if x > 0.0 else (x if math.isnan(x) else 0.0)
           for x in (pc[0][0], pc[1][1], pc[2][2])]
    vals = (sol.t_s, math.degrees(lat), math.degrees(lon), alt, enu[0], enu[1], enu[2],
            v[0], v[1], v[2], sol.roll_rad, sol.pitch_rad, sol.yaw_rad, sig[0], sig[1], sig[2],
            pc[0][1], pc[0][2], pc[1][2])
    tail = (f"{len(sol.sats_used)},{len(sol.sats_excluded)},{pl_cells(pl)},"
            f"{'|'.join(sorted(flags))}\n")
    if all(map(math.isfinite, vals)):  # one C-level format (the same digits as format())
        return _NAV_ROW_FORMAT % tuple(map(float, vals)) + tail
    cols = [format(float(x), f) if math.isfinite(x) else "nan" for x, f in zip(vals, _NAV_FORMATS, strict=False)]
    return ",".join(cols) + "," + tail


def innovation_row(r: InnovationRecord) -> str:
    return ",".join([
        _f(r.t_s, ".6f"), r.source, _f(r.observation, ".4f"), _f(r.observation_variance, ".6g"),
        _f(r.innovation, ".4f"), _f(r.innovation_variance, ".6g"), _f(r.test_ratio, ".6g"),
        "1" if r.fused else "0", "1" if r.rejected else "0",
    ]) + "\n"


def _open_table(path: Path, columns: tuple[str, ...], append: bool) -> TextIO:
    header = ",".join(columns) + "\n"
    if append and path.exists() and path.stat().st_size > 0:
        with open(path, "rb+") as fh:  # drop a partial last line (the process was killed mid-write)
            data = fh.read()
            cut = data.rfind(b"\n") + 1
            if cut < len(data):
                fh.truncate(cut)
        fh = open(path, "a", newline="", buffering=1 << 20)
        if cut == 0:
            fh.write(header)
        return fh
    fh = open(path, "w", newline="", buffering=1 << 20)
    fh.write(header)
    return fh


class NavOutputFiles:
    """Both CSVs of one estimator, written as the horizon advances (buffered; flush at the end)."""

    def __init__(self, out_dir: Path, estimator: str, plane: TangentPlane, append: bool = False):
        """``append``: a restarted nav computer continues the files of the run (no second
        header; a last line cut by the kill is dropped first), so readers of ``nav_*.csv`` see
        one table; a file that does not exist yet is started as usual."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        self.plane = plane
        self.nav_path = nav_csv_path(out_dir, estimator)
        self.innov_path = innovations_csv_path(out_dir, estimator)
        self._nav: TextIO = _open_table(self.nav_path, NAV_COLUMNS, append)
        self._inn: TextIO = _open_table(self.innov_path, INNOVATION_COLUMNS, append)
        self.nav_rows = 0
        self.innovation_rows = 0
        # the first failed write (a full disk): rows stop, navigation goes on, the report and
        # the process's exit status say so
        self.write_error: str | None = None

    def _failed(self, path: Path, exc: OSError) -> None:
        if self.write_error is None:
            self.write_error = f"{path.name}: {describe_os_error(exc)}"
            print(f"nav_computer: cannot write {self.write_error}; rows stop here",
                  file=sys.stderr, flush=True)

    def write_solution(self, sol: NavSolution, flags: frozenset[str] | set[str],
                       pl=None) -> None:
        if self.write_error is not None:
            return
        try:
            self._nav.write(nav_row(sol, self.plane, flags, pl))
        except OSError as exc:
            self._failed(self.nav_path, exc)
            return
        self.nav_rows += 1

    def write_innovations(self, records: list[InnovationRecord]) -> None:
        if self.write_error is not None:
            return
        try:
            for r in records:
                self._inn.write(innovation_row(r))
        except OSError as exc:
            self._failed(self.innov_path, exc)
            return
        self.innovation_rows += len(records)

    def flush(self) -> None:
        for fh, path in ((self._nav, self.nav_path), (self._inn, self.innov_path)):
            try:
                fh.flush()
            except OSError as exc:
                self._failed(path, exc)

    def close(self) -> None:
        for fh, path in ((self._nav, self.nav_path), (self._inn, self.innov_path)):
            if fh.closed:
                continue
            try:
                fh.close()
            except OSError as exc:
                self._failed(path, exc)
