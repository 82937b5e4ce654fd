"""EGM96 geoid undulation N (m): height above mean sea level = ellipsoid height - N.

The grid is EGM96 on a 15-arc-minute grid as PROJ ships it (``egm96_15.gtx``, NGA's EGM96
undulations with respect to WGS 84), from Debian's ``proj-data`` package (``/usr/share/proj``)
or any other directory on ``$PROJ_DATA`` / ``$PROJ_LIB`` / ``$ARCHYTAS_GEOID_DIR``; nothing is
downloaded.  Interpolation is bilinear between the four grid posts around the point, as PROJ's
``vgridshift`` does with this grid.  The 15' grid differs from the full degree-360 spherical
harmonic synthesis by a few centimetres over oceans and flat land, up to about a decimetre in
steep terrain (NGA, EGM96 README); the receiver reports heights at millimetre resolution but its
own vertical error is metres, so the grid is not the limit.

GTX layout (NOAA VDatum / PROJ): big-endian header of four float64 (south-west latitude and
longitude of the first post, latitude and longitude spacing, degrees) and two int32 (rows,
columns), then rows x columns float32 undulations, rows from south to north, each row from west to
east; -88.8888 marks a missing post.

When no grid is found, ``load_default()`` raises ``GeoidUnavailable`` naming the directories
searched and the package to install; callers decide what to do and must say it (the rover
emulator then reports hMSL = ellipsoid height, prints the reason in its log and records
``geoid: unavailable`` in its report: off by the local undulation, -33 m at the approach's
runway).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

GRID_NAME = "egm96_15.gtx"
SEARCH_DIRS_DEFAULT = ("/usr/share/proj", "/usr/local/share/proj")
MISSING = -88.8888


class GeoidUnavailable(RuntimeError):
    """No EGM96 grid file on this machine."""


@dataclass(frozen=True)
class GeoidGrid:
    lat0_deg: float
    lon0_deg: float
    dlat_deg: float
    dlon_deg: float
    n_m: np.ndarray  # (rows, cols) float64, rows south to north
    source: str

    @classmethod
    def from_gtx(cls, path: str | Path) -> GeoidGrid:
        p = Path(path)
        data = p.read_bytes()
        if len(data) < 40:
            raise ValueError(f"{p}: not a GTX grid (shorter than its 40-byte header)")
        lat0, lon0, dlat, dlon = struct.unpack(">4d", data[:32])
        rows, cols = struct.unpack(">2i", data[32:40])
        if rows < 2 or cols < 2 or len(data) != 40 + 4 * rows * cols or dlat <= 0 or dlon <= 0:
            raise ValueError(f"{p}: GTX header ({rows} x {cols}) disagrees with the file size "
                             f"{len(data)}")
        grid = np.frombuffer(data, dtype=">f4", offset=40).astype(np.float64).reshape(rows, cols)
        return cls(lat0, lon0, dlat, dlon, grid, str(p))

    @property
    def wraps_longitude(self) -> bool:
        return abs(self.n_m.shape[1] * self.dlon_deg - 360.0) < 1e-9

    def undulation_m(self, lat_deg: float, lon_deg: float) -> float:
        """N at (lat, lon) in degrees; ValueError outside the grid or on a missing post."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)) or abs(lat_deg) > 90.0:
            raise ValueError(f"geoid: latitude {lat_deg!r} / longitude {lon_deg!r} out of range")
        rows, cols = self.n_m.shape
        y = (lat_deg - self.lat0_deg) / self.dlat_deg
        x = lon_deg - self.lon0_deg
        if self.wraps_longitude:
            x %= 360.0
        x /= self.dlon_deg
        i = min(max(int(math.floor(y)), 0), rows - 2)
        fy = y - i
        j = int(math.floor(x))
        fx = x - j
        if self.wraps_longitude:
            j0, j1 = j % cols, (j + 1) % cols
        else:
            if j < 0 or j > cols - 1 or (j == cols - 1 and fx > 0):
                raise ValueError(f"geoid: longitude {lon_deg} outside the grid {self.source}")
            j0, j1 = j, min(j + 1, cols - 1)
        g = self.n_m
        posts = (g[i, j0], g[i, j1], g[i + 1, j0], g[i + 1, j1])
        if any(abs(v - MISSING) < 1e-3 for v in posts):
            raise ValueError(f"geoid: no data at {lat_deg}, {lon_deg} in {self.source}")
        # bilinear: (1-fy)[(1-fx) N00 + fx N01] + fy[(1-fx) N10 + fx N11]
        return float((1 - fy) * ((1 - fx) * posts[0] + fx * posts[1])
                     + fy * ((1 - fx) * posts[2] + fx * posts[3]))

    def msl_height_m(self, ellipsoid_height_m: float, lat_deg: float, lon_deg: float) -> float:
        """Orthometric (mean-sea-level) height: h - N."""
        return ellipsoid_height_m - self.undulation_m(lat_deg, lon_deg)


def search_dirs() -> list[Path]:
    out = []
    for var in ("ARCHYTAS_GEOID_DIR", "PROJ_DATA", "PROJ_LIB"):
        for d in os.environ.get(var, "").split(os.pathsep):
            if d:
                out.append(Path(d))
    out += [Path(d) for d in SEARCH_DIRS_DEFAULT]
    return out


@lru_cache(maxsize=1)
def load_default() -> GeoidGrid:
    """The EGM96 15' grid from the first search directory that has it (cached per process)."""
    dirs = search_dirs()
    for d in dirs:
        p = d / GRID_NAME
        if p.is_file():
            return GeoidGrid.from_gtx(p)
    raise GeoidUnavailable(
        f"no EGM96 grid {GRID_NAME} in {', '.join(str(d) for d in dirs)}; install Debian's "
        "proj-data (apt-get install proj-data) or point $ARCHYTAS_GEOID_DIR at a folder holding "
        "it")
