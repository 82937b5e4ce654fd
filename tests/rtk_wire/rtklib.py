"""RTKLIB as the independent engine (Debian's ``rtklib`` package: ``convbin``, ``rnx2rtkp``):
a run folder's ``rover.ubx`` and ``base.rtcm3`` -> RINEX 3.03 -> a kinematic L1 RTK solution
with the station's ARP from its own 1005 / 1006, compared with the run's ``truth.csv`` antenna
track.  ``python -m tests.rtk_wire.rtklib RUN [--soltype forward|combined]`` prints the figures.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import math
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from archytas.contracts import rtcm3
from archytas.gpstime import GPSTime

# rnx2rtkp options (RTKLIB 2.4.3 manual, Appendix C): L1 GPS kinematic, broadcast ionosphere and
# Saastamoinen troposphere at both ends, continuous integer ambiguity resolution (ratio test 3);
# phase error 3 mm + 3 mm / sin(el), code / phase error ratio 100 (RTKLIB's defaults)
CONF = """\
pos1-posmode       =kinematic
pos1-frequency     =l1
pos1-soltype       ={soltype}
pos1-elmask        =10
pos1-navsys        =1
pos1-ionoopt       =brdc
pos1-tropopt       =saas
pos2-armode        =continuous
pos2-arthres       =3
pos2-arminfix      =10
pos2-elmaskar      =10
out-solformat      =xyz
out-outhead        =on
stats-eratio1      =100
stats-errphase     =0.003
stats-errphaseel   =0.003
stats-prnaccelh    =3
stats-prnaccelv    =1
ant2-postype       =xyz
ant2-pos1          ={x:.4f}
ant2-pos2          ={y:.4f}
ant2-pos3          ={z:.4f}
"""


def have_rtklib() -> bool:
    return shutil.which("convbin") is not None and shutil.which("rnx2rtkp") is not None


@dataclass(frozen=True)
class RtkResult:
    epochs: int
    fixed: int
    float_: int
    fix_rate: float
    fixed_h95_m: float
    fixed_v95_m: float
    fixed_h_max_m: float
    fixed_v_max_m: float
    float_h95_m: float
    float_v95_m: float
    first_fix_s: float  # seconds from the first solution to the first fixed one (nan: never)

    def line(self) -> str:
        return (f"{self.epochs} epochs, fixed {self.fixed} ({100 * self.fix_rate:.1f} %), "
                f"fixed H95 {self.fixed_h95_m:.3f} m V95 {self.fixed_v95_m:.3f} m "
                f"(max {self.fixed_h_max_m:.3f} / {self.fixed_v_max_m:.3f}), float H95 "
                f"{self.float_h95_m:.3f} V95 {self.float_v95_m:.3f}, first fix after "
                f"{self.first_fix_s:.0f} s")


def _exe(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise FileNotFoundError(f"{name} not found: apt-get install rtklib")
    return path


def station_arp(base_rtcm3: Path) -> tuple[float, float, float]:
    for m in rtcm3.RtcmDecoder().feed_stream(base_rtcm3.read_bytes()):
        if isinstance(m, rtcm3.StationPosition):
            return m.arp_ecef_m
    raise ValueError(f"{base_rtcm3}: no 1005 / 1006 station position")


def solve(run: Path, work: Path, soltype: str = "combined") -> Path:
    """convbin + rnx2rtkp; returns the .pos file."""
    run, work = Path(run), Path(work)
    work.mkdir(parents=True, exist_ok=True)
    start = _start_utc(run)
    q = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, timeout=300)
    convbin, rnx2rtkp = _exe("convbin"), _exe("rnx2rtkp")
    subprocess.run([convbin, "-r", "ubx", "-v", "3.03", "-od", "-os", "-o",
                    str(work / "rover.obs"), "-n", str(work / "rover.nav"),
                    str(run / "rover.ubx")], **q)  # type: ignore[call-overload]
    subprocess.run([convbin, "-r", "rtcm3", "-tr", start.strftime("%Y/%m/%d"),
                    start.strftime("%H:%M:%S"), "-v", "3.03", "-od", "-os", "-o",
                    str(work / "base.obs"), "-n", str(work / "base.nav"),
                    str(run / "base.rtcm3")], **q)  # type: ignore[call-overload]
    x, y, z = station_arp(run / "base.rtcm3")
    conf = work / "rtk.conf"
    conf.write_text(CONF.format(soltype=soltype, x=x, y=y, z=z))
    pos = work / f"rtk_{soltype}.pos"
    subprocess.run([rnx2rtkp, "-k", str(conf), "-o", str(pos), str(work / "rover.obs"),
                    str(work / "base.obs"), str(work / "base.nav"), str(work / "rover.nav")],
                   **q)  # type: ignore[call-overload]
    return pos


def _start_utc(run: Path) -> dt.datetime:
    for line in (run / "scenario.toml").read_text().splitlines():
        if line.startswith("start_utc"):
            return dt.datetime.fromisoformat(line.split("=", 1)[1].strip().strip('"'))
    raise ValueError(f"{run}/scenario.toml: no start_utc")


def evaluate(run: Path, pos: Path) -> RtkResult:
    """RTKLIB's positions against the truth antenna track (interpolated at each solution's GPS
    time), east/north/up at the truth position."""
    cols = ("gps_week", "gps_tow_s", "ant_pos_ecef_m_x", "ant_pos_ecef_m_y", "ant_pos_ecef_m_z",
            "ant_lat_rad", "ant_lon_rad")
    with open(Path(run) / "truth.csv") as f:
        r = csv.reader(f)
        head = next(r)
        ix = [head.index(c) for c in cols]
        tr = np.array([[float(row[i]) for i in ix] for row in r])
    t_truth = tr[:, 0] * 604800.0 + tr[:, 1]
    sol = []
    for line in pos.read_text().splitlines():
        if line.startswith("%") or not line.strip():
            continue
        p = line.split()
        t = dt.datetime.strptime(f"{p[0]} {p[1]}", "%Y/%m/%d %H:%M:%S.%f")
        # rnx2rtkp writes GPS time (no leap seconds): GPSTime.from_utc would add them
        t_gps = GPSTime.from_utc(t.replace(tzinfo=dt.UTC)).seconds - _leap(t)
        sol.append((t_gps, float(p[2]), float(p[3]), float(p[4]), int(p[5])))
    a = np.array(sol)
    truth = np.column_stack([np.interp(a[:, 0], t_truth, tr[:, k]) for k in (2, 3, 4, 5, 6)])
    e = a[:, 1:4] - truth[:, :3]
    lat, lon = truth[:, 3], truth[:, 4]
    east = np.column_stack([-np.sin(lon), np.cos(lon), np.zeros_like(lon)])
    north = np.column_stack([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
    up = np.column_stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    h = np.hypot((e * east).sum(1), (e * north).sum(1))
    v = np.abs((e * up).sum(1))
    q = a[:, 4]
    fx, fl = q == 1, q == 2

    def p95(x: np.ndarray) -> float:
        return float(np.percentile(x, 95)) if len(x) else math.nan

    first = float(a[fx, 0].min() - a[:, 0].min()) if fx.any() else math.nan
    return RtkResult(len(q), int(fx.sum()), int(fl.sum()), float(fx.mean()), p95(h[fx]),
                     p95(v[fx]), float(h[fx].max()) if fx.any() else math.nan,
                     float(v[fx].max()) if fx.any() else math.nan, p95(h[fl]), p95(v[fl]), first)


def _leap(t: dt.datetime) -> int:
    from archytas.gpstime import gps_utc_leap_s

    return gps_utc_leap_s(t.replace(tzinfo=dt.UTC))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path)
    ap.add_argument("--soltype", default="combined", choices=("forward", "combined"))
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    work = a.work or a.run / "rtklib"
    print(evaluate(a.run, solve(a.run, work, a.soltype)).line())


if __name__ == "__main__":
    main()
