"""The monitor's picture of the aircraft, built from decoded MAVLink messages (and truth).

``LiveState.on_mavlink(msg, now_s)`` folds each message in; ``snapshot()`` is the JSON the
dashboard and the text line show.  Conversions at this boundary only: MAVLink's NED and integer
units (degE7, mm, cm/s) into the bench's ENU metres of the scenario tangent plane.

What each field is read from (the nav computer's MAVLink set, DESIGN.md section 2):
- position: GLOBAL_POSITION_INT (lat/lon degE7, alt mm above MSL per MAVLink, the nav
  computer's EGM96 height; back to the ellipsoid height with the same geoid for the tangent
  plane, exact to the 1 mm quantisation);
- +/-3 sigma: LOCAL_POSITION_NED_COV covariance when sent, else ESTIMATOR_STATUS
  pos_horiz/vert_accuracy (1 sigma), else GPS_RAW_INT h_acc/v_acc;
- satellites: GPS_RAW_INT satellites_visible; used/excluded from NAMED_VALUE_INT/FLOAT
  ``SATS_USED``/``SATS_EXCL`` when sent, else GPS2_RAW dgps_numch;
- DGPS age: GPS2_RAW dgps_age (ms) or NAMED_VALUE_FLOAT ``DGPS_AGE`` (s);
- estimator flags: ESTIMATOR_STATUS flags (ESTIMATOR_STATUS_FLAGS names);
- protection levels: NAMED_VALUE_FLOAT ``HPL`` / ``VPL`` (m; inf = not available);
- events: STATUSTEXT (and the bench's ``archytas/log/*`` events when subscribed).
Time: nav time = time_boot_ms + offset learned from SYSTEM_TIME (UNIX -> GPS); until one
arrives, errors against truth use the latest truth sample ("approximate").

Any message can carry any value (a float field NaN or inf, a UNIX time of 2^63 us): every
handler is guarded.  A value the picture cannot hold (a satellite count that is not a finite
integer, a UNIX time outside ``UNIX_USEC_RANGE``) is dropped and counted in ``rejected`` by
``<MSG>:<field>``; an exception in a handler is counted in ``handler_errors`` by
``<MSG>:<exception>`` and printed once per kind.  Neither ever stops the monitor.
"""

from __future__ import annotations

import bisect
import datetime as _dt
import math
import sys
import threading
from collections import Counter, deque

import numpy as np

from archytas.gpstime import GPSTime
from ground_station.runio import Geometry

ESTIMATOR_FLAG_NAMES = {
    1: "attitude", 2: "velocity_horiz", 4: "velocity_vert", 8: "pos_horiz_rel",
    16: "pos_horiz_abs", 32: "pos_vert_abs", 64: "pos_vert_agl", 128: "const_pos_mode",
    256: "pred_pos_horiz_rel", 512: "pred_pos_horiz_abs", 1024: "gps_glitch", 2048: "accel_error",
}
GPS_FIX_NAMES = {0: "no gps", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float",
                 6: "RTK fixed", 7: "static", 8: "PPP"}
HISTORY = 3000  # points kept per series for the page
# SYSTEM_TIME.time_unix_usec accepted: from the GPS epoch (1980-01-06) to 2100-01-01; outside
# it the offset to GPS time would be meaningless (and datetime cannot hold 2^63 us)
UNIX_USEC_RANGE = (315_964_800 * 10**6, 4_102_444_800 * 10**6)
SATS_MAX = 255  # a satellite count (NAMED_VALUE SATS_USED / SATS_EXCL): 0..255


class Rejected(ValueError):
    """A field value the live picture cannot hold; counted, never fatal."""

    def __init__(self, field: str, value) -> None:
        super().__init__(f"{field} = {value!r}")
        self.field = field


def _count(value, field: str) -> int:
    """A satellite count from a NAMED_VALUE_INT/FLOAT: a finite integer in 0..SATS_MAX."""
    v = float(value)
    if not math.isfinite(v) or v != round(v) or not 0 <= v <= SATS_MAX:
        raise Rejected(field, value)
    return int(v)


def _finite_or_reject(value, field: str) -> float:
    v = float(value)
    if math.isnan(v):
        raise Rejected(field, value)
    return v


def unix_to_gps_s(unix_s: float) -> float:
    return GPSTime.from_utc(_dt.datetime.fromtimestamp(unix_s, _dt.UTC)).seconds


def flag_names(flags: int) -> list[str]:
    return [n for bit, n in ESTIMATOR_FLAG_NAMES.items() if flags & bit]


class LiveState:
    """Thread-safe: the MAVLink loop and the truth subscriber write, the web server reads."""

    def __init__(self, geo: Geometry | None):
        self.geo = geo
        self._lock = threading.Lock()
        self.counts: Counter = Counter()
        self.pos: dict = {}
        self.att: dict = {}
        self.gps: dict = {}
        self.est: dict = {}
        self.sigma_enu_m: list[float] | None = None
        self.sigma_source: str | None = None
        self.dgps_age_s: float | None = None
        self.sats_used: int | None = None
        self.sats_excluded: int | None = None
        self.hpl_m: float | None = None  # protection levels (NAMED_VALUE_FLOAT HPL / VPL)
        self.vpl_m: float | None = None
        self.heartbeat: dict = {}
        self.events: deque = deque(maxlen=100)
        self.boot_to_gps_s: float | None = None
        self.error_enu_m: list[float] | None = None
        self.error_approx = True
        self.track: deque = deque(maxlen=HISTORY)  # (e, n, u) nav
        self.truth_track: deque = deque(maxlen=HISTORY)
        self.err_hist: deque = deque(maxlen=HISTORY)  # (t, e, n, u, 3se, 3sn, 3su)
        self._truth_t: list[float] = []
        self._truth_enu: list[tuple] = []
        self.last_truth: tuple | None = None
        self.link: dict = {}
        self.t0_gps_s: float | None = geo.start_gps_s if geo is not None else None
        self.updates = 0
        self.rejected: Counter = Counter()  # "<MSG>:<field>" -> values dropped
        self.handler_errors: Counter = Counter()  # "<MSG>:<exception type>" -> handler failures

    # ---------------------------------------------------------------- truth (ground station only)

    def on_truth(self, gps_s: float, pos_ecef_m) -> None:
        if self.geo is None:
            return
        enu = self.geo.ecef_to_enu(np.asarray(pos_ecef_m, float))
        with self._lock:
            self._truth_t.append(gps_s)
            self._truth_enu.append(tuple(float(x) for x in enu))
            if len(self._truth_t) > 20000:  # 100 s at 200 Hz
                del self._truth_t[:10000]
                del self._truth_enu[:10000]
            self.last_truth = (gps_s, tuple(float(x) for x in enu))
            if len(self._truth_t) % 20 == 0:
                self.truth_track.append(self.last_truth[1])

    def _truth_at(self, gps_s: float | None) -> tuple | None:
        if not self._truth_t:
            return None
        if gps_s is None:
            return self._truth_enu[-1]
        i = bisect.bisect_left(self._truth_t, gps_s)
        if i <= 0 or i >= len(self._truth_t):
            return None
        t0, t1 = self._truth_t[i - 1], self._truth_t[i]
        a = (gps_s - t0) / (t1 - t0) if t1 > t0 else 0.0
        p0, p1 = self._truth_enu[i - 1], self._truth_enu[i]
        return tuple(p0[k] + a * (p1[k] - p0[k]) for k in range(3))

    # ---------------------------------------------------------------- MAVLink

    def on_event(self, source: str, severity: int, text: str, t_s: float) -> None:
        with self._lock:
            self.events.append({"t": round(t_s, 3), "source": source, "severity": severity,
                                "text": text})

    def on_mavlink(self, msg, now_s: float) -> None:
        """Fold one message in; never raises (see the module doc)."""
        try:
            t = str(msg.get_type())
        except Exception as exc:  # noqa: BLE001 -- a message object that cannot say its type
            self._handler_failed("?", exc)
            return
        if t == "BAD_DATA":
            return
        with self._lock:
            self.counts[t] += 1
            self.updates += 1
            handler = getattr(self, f"_m_{t.lower()}", None)
            if handler is None:
                return
            try:
                handler(msg, now_s)
            except Rejected as exc:
                self.rejected[f"{t}:{exc.field}"] += 1
            except Exception as exc:  # noqa: BLE001 -- one message never stops the monitor
                self._handler_failed(t, exc)

    def _handler_failed(self, msg_type: str, exc: Exception) -> None:
        key = f"{msg_type}:{type(exc).__name__}"
        self.handler_errors[key] += 1
        if self.handler_errors[key] == 1:  # once per kind: a flood must not flood the log
            print(f"ground_station: {msg_type} not handled ({type(exc).__name__}: {exc}); "
                  "counted in the report, further ones silently", file=sys.stderr)

    def note_failure(self, source: str, exc: Exception) -> None:
        """A failure outside the MAVLink handlers (the truth or log subscriber), counted alike."""
        with self._lock:
            self._handler_failed(source, exc)

    def health(self) -> dict:
        """For the report: values dropped and handler failures, by kind."""
        with self._lock:
            return {"rejected": dict(self.rejected), "handler_errors": dict(self.handler_errors)}

    def _m_heartbeat(self, m, now_s):
        self.heartbeat = {"type": m.type, "autopilot": m.autopilot, "base_mode": m.base_mode,
                          "custom_mode": m.custom_mode, "system_status": m.system_status}

    def _undulation_m(self, lat_deg: float, lon_deg: float) -> float:
        """EGM96 N at the position (``archytas.geoid``, the grid the nav computer uses); 0 when
        the grid is not installed (the nav computer then sends ellipsoid heights too)."""
        grid = getattr(self, "_geoid", None)
        if grid is None:
            from archytas.geoid import GeoidUnavailable, load_default

            try:
                grid = load_default()
            except (GeoidUnavailable, OSError, ValueError):
                grid = False
            self._geoid = grid
        return grid.undulation_m(lat_deg, lon_deg) if grid else 0.0

    def _m_system_time(self, m, now_s):
        if m.time_unix_usec == 0:  # MAVLink: 0 = the sender has no UNIX time
            return
        if not UNIX_USEC_RANGE[0] <= m.time_unix_usec <= UNIX_USEC_RANGE[1]:
            raise Rejected("time_unix_usec", m.time_unix_usec)
        self.boot_to_gps_s = unix_to_gps_s(m.time_unix_usec / 1e6) - m.time_boot_ms / 1e3

    def _m_global_position_int(self, m, now_s):
        lat, lon, alt_msl = m.lat / 1e7, m.lon / 1e7, m.alt / 1e3
        if not -90.0 <= lat <= 90.0:
            raise Rejected("lat", m.lat)
        if not -180.0 <= lon <= 180.0:
            raise Rejected("lon", m.lon)
        alt = alt_msl + self._undulation_m(lat, lon)  # ellipsoid height
        p = {"lat_deg": lat, "lon_deg": lon, "alt_m": alt, "alt_msl_m": alt_msl,
             "relative_alt_m": m.relative_alt / 1e3,
             "ve_mps": m.vy / 100.0, "vn_mps": m.vx / 100.0, "vu_mps": -m.vz / 100.0,
             "heading_deg": m.hdg / 100.0 if m.hdg != 65535 else None,
             "time_boot_ms": m.time_boot_ms}
        gps_s = ((m.time_boot_ms / 1e3 + self.boot_to_gps_s)
                 if self.boot_to_gps_s is not None else None)
        p["gps_s"] = gps_s
        if self.geo is not None:
            enu = self.geo.geodetic_to_enu(math.radians(lat), math.radians(lon), alt)
            p["e_m"], p["n_m"], p["u_m"] = (float(x) for x in enu)
            self.track.append((p["e_m"], p["n_m"], p["u_m"]))
            rf = self.geo.runway_frame(np.asarray([enu]))
            if rf is not None:
                dist, cross, h = (float(a[0]) for a in rf)
                gp = math.tan(math.radians(self.geo.glide_path_deg))
                p.update(dist_to_threshold_m=dist, lateral_dev_m=cross, height_above_thr_m=h,
                         vertical_dev_m=h - max(dist, 0.0) * gp)
            ref = self._truth_at(gps_s)
            if ref is not None:
                self.error_approx = gps_s is None
                self.error_enu_m = [p["e_m"] - ref[0], p["n_m"] - ref[1], p["u_m"] - ref[2]]
                tt = (gps_s if gps_s is not None else self.last_truth[0]) - (self.t0_gps_s or 0.0)
                s3 = [3 * s for s in self.sigma_enu_m] if self.sigma_enu_m else [None] * 3
                self.err_hist.append((round(tt, 3), *self.error_enu_m, *s3))
        self.pos = p

    def _m_attitude(self, m, now_s):
        self.att = {"roll_deg": math.degrees(m.roll), "pitch_deg": math.degrees(m.pitch),
                    "yaw_deg": math.degrees(m.yaw)}

    def _m_gps_raw_int(self, m, now_s):
        self.gps = {"fix_type": m.fix_type, "fix": GPS_FIX_NAMES.get(m.fix_type, str(m.fix_type)),
                    "satellites_visible": m.satellites_visible,
                    "eph": m.eph / 100.0 if m.eph != 65535 else None,
                    "epv": m.epv / 100.0 if m.epv != 65535 else None}
        if self.sigma_source in (None, "GPS_RAW_INT") and getattr(m, "h_acc", 0):
            h, v = m.h_acc / 1e3, m.v_acc / 1e3
            self.sigma_enu_m = [h / math.sqrt(2), h / math.sqrt(2), v]
            self.sigma_source = "GPS_RAW_INT"

    def _m_gps2_raw(self, m, now_s):
        self.dgps_age_s = m.dgps_age / 1e3
        if self.sats_used is None or self.sigma_source != "NAMED":
            self.gps["dgps_numch"] = m.dgps_numch

    def _m_estimator_status(self, m, now_s):
        self.est = {"flags": m.flags, "flag_names": flag_names(m.flags),
                    "pos_horiz_ratio": m.pos_horiz_ratio, "pos_vert_ratio": m.pos_vert_ratio,
                    "vel_ratio": m.vel_ratio, "pos_horiz_accuracy_m": m.pos_horiz_accuracy,
                    "pos_vert_accuracy_m": m.pos_vert_accuracy}
        if self.sigma_source != "LOCAL_POSITION_NED_COV" and m.pos_horiz_accuracy > 0:
            h = m.pos_horiz_accuracy
            self.sigma_enu_m = [h / math.sqrt(2), h / math.sqrt(2), m.pos_vert_accuracy]
            self.sigma_source = "ESTIMATOR_STATUS"

    def _m_local_position_ned_cov(self, m, now_s):
        c = m.covariance  # upper triangle of the 9x9 [x y z vx vy vz ax ay az] NED, row-major
        if c and math.isfinite(c[0]):
            sn, se, sd = math.sqrt(max(c[0], 0)), math.sqrt(max(c[9], 0)), math.sqrt(max(c[17], 0))
            self.sigma_enu_m = [se, sn, sd]
            self.sigma_source = "LOCAL_POSITION_NED_COV"

    def _named(self, name: str, value: float) -> None:
        n = (name if isinstance(name, str) else bytes(name).decode(errors="replace")).upper()
        if n == "DGPS_AGE":
            self.dgps_age_s = _finite_or_reject(value, n)
        elif n == "SATS_USED":
            self.sats_used = _count(value, n)
        elif n in ("SATS_EXCL", "SATS_EXCLUDED"):
            self.sats_excluded = _count(value, n)
        elif n == "HPL":  # inf = not available (kept; shown as None)
            self.hpl_m = _finite_or_reject(value, n)
        elif n == "VPL":
            self.vpl_m = _finite_or_reject(value, n)

    def _m_named_value_float(self, m, now_s):
        self._named(m.name, m.value)

    def _m_named_value_int(self, m, now_s):
        self._named(m.name, m.value)

    def _m_statustext(self, m, now_s):
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        self.events.append({"t": round(now_s, 3), "source": f"mavlink {m.get_srcSystem()}",
                            "severity": m.severity, "text": text.rstrip("\x00")})

    # ---------------------------------------------------------------- view

    def snapshot(self, max_points: int = 600) -> dict:
        with self._lock:
            def thin(d):
                seq = list(d)
                step = max(1, len(seq) // max_points)
                return seq[::step][-max_points:]

            geo = None
            if self.geo is not None:
                rw = self.geo.runway_outline_enu()
                geo = {"runway_enu": rw.tolist() if rw is not None else None,
                       "glide_path_deg": self.geo.glide_path_deg, "kind": self.geo.kind}
            return {
                "updates": self.updates,
                "counts": dict(self.counts),
                "pos": self.pos, "att": self.att, "gps": self.gps, "est": self.est,
                "sigma_enu_m": self.sigma_enu_m, "sigma_source": self.sigma_source,
                "dgps_age_s": self.dgps_age_s,
                "sats_used": self.sats_used if self.sats_used is not None
                else self.gps.get("dgps_numch"),
                "sats_excluded": self.sats_excluded,
                # JSON has no inf: a level not available (inf) is None
                "hpl_m": _finite(self.hpl_m), "vpl_m": _finite(self.vpl_m),
                "error_enu_m": self.error_enu_m, "error_approx": self.error_approx,
                "truth_available": bool(self._truth_t),
                "track": thin(self.track), "truth_track": thin(self.truth_track),
                "err_hist": thin(self.err_hist),
                "events": list(self.events)[-30:],
                "heartbeat": self.heartbeat,
                "link": self.link,
                "geometry": geo,
            }

    def text_line(self) -> str:
        s = self.snapshot(max_points=1)
        p, g, lk = s["pos"], s["gps"], s["link"]
        err = s["error_enu_m"]
        parts = [
            f"link {'OK' if lk.get('alive') else 'LOST'} loss {lk.get('loss_pct', 0):.1f}%",
            f"msgs {lk.get('received', 0)}",
            (f"pos {p['lat_deg']:.6f},{p['lon_deg']:.6f} alt {p['alt_m']:.1f}m" if p else "pos -"),
            f"fix {g.get('fix', '-')} sats {g.get('satellites_visible', '-')}",
            f"dgps age {s['dgps_age_s']:.1f}s" if s["dgps_age_s"] is not None else "dgps -",
            (f"err E{err[0]:+.2f} N{err[1]:+.2f} U{err[2]:+.2f}m" if err else "err -"),
            (f"PL H{_pl(s['hpl_m'])} V{_pl(s['vpl_m'])}" if self.hpl_m is not None else ""),
            ("flags " + ",".join(s["est"].get("flag_names", [])) if s["est"] else ""),
        ]
        return " | ".join(x for x in parts if x)


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def _pl(x: float | None) -> str:
    return f"{x:.1f}m" if x is not None else " n/a"
