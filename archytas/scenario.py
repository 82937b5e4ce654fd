"""Scenario files (TOML, ``scenarios/<name>.toml``) and configuration precedence.

Precedence for the overridable keys: command-line flags, then environment variables (so compose
can set them), then the scenario file.  A bad value raises ``ConfigError`` naming the key and the
allowed values, before any process starts.  See ``scenarios/README.md`` for every key.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from archytas.contracts.integrity import DEFAULT_OPERATION, OPERATIONS
from archytas.gpstime import GPSTime

# scenarios are looked up by name here: $ARCHYTAS_SCENARIO_DIR, else the repository's scenarios/
SCENARIO_DIR = Path(os.environ.get("ARCHYTAS_SCENARIO_DIR")
                    or Path(__file__).resolve().parent.parent / "scenarios")
MODES = ("fast", "realtime")
GNSS_PROFILES = ("thesis-1994", "modern")
IMU_GRADES = ("thesis-1994", "consumer-mems", "industrial", "tactical", "navigation")
ESTIMATORS = ("complementary", "ekf", "rtk")
FLIGHT_PLANS = ("half-doublet", "approach")
REPLAY_VARIANTS = ESTIMATORS + tuple(f"{e}-noaccel" for e in ESTIMATORS)
AIRCRAFT = ("c172x", "c172p")

# key -> environment variable (the overridable subset)
ENV_KEYS = {
    "seed": "ARCHYTAS_SEED",
    "duration_s": "ARCHYTAS_DURATION_S",
    "mode": "ARCHYTAS_MODE",
    "gnss.profile": "ARCHYTAS_PROFILE",
    "reference_station.observations": "ARCHYTAS_BASE_OBSERVATIONS",
    "imu.grade": "ARCHYTAS_IMU_GRADE",
    "nav.estimator": "ARCHYTAS_ESTIMATOR",
    "gnss_bridge.enabled": "ARCHYTAS_GNSS_BRIDGE",
    "gnss_bridge.listen_host": "ARCHYTAS_GNSS_LISTEN",
}


class ConfigError(ValueError):
    """One clear message naming the key, the value and what is allowed."""


@dataclass(frozen=True)
class Site:
    name: str
    lat_deg: float
    lon_deg: float
    alt_m: float  # WGS-84 ellipsoidal height

    @property
    def lat_rad(self) -> float:
        return math.radians(self.lat_deg)

    @property
    def lon_rad(self) -> float:
        return math.radians(self.lon_deg)


BASE_OBSERVATIONS = ("1004", "msm4", "msm7")  # the station's observation message set


@dataclass(frozen=True)
class StationSite(Site):
    """The reference station: its site and the RTCM 3 observation messages it sends
    (``observations``: "1004" = 1005 + 1019 + 1004, the default; "msm4" / "msm7" = 1006 +
    1033 + 1019 + 1074 / 1077; emulators.reference_station)."""

    observations: str = "1004"


@dataclass(frozen=True)
class TimeSpec:
    start_utc: _dt.datetime
    utc_offset_h: float  # local civil time = UTC + offset (the seed's 13:00 local)

    @property
    def start_gps(self) -> GPSTime:
        return GPSTime.from_utc(self.start_utc)

    @property
    def start_local(self) -> _dt.datetime:
        return self.start_utc + _dt.timedelta(hours=self.utc_offset_h)


# ILS reference datum height above the threshold: ICAO Annex 10 Vol. I 3.1.5.1.4 (15 m, 50 ft).
# Here, not in the flight dynamics, because the ground station's evaluation draws it too.
REFERENCE_DATUM_HEIGHT_M = 15.0


@dataclass(frozen=True)
class Runway:
    name: str
    threshold_lat_deg: float
    threshold_lon_deg: float
    threshold_alt_m: float  # ellipsoidal height of the threshold
    heading_true_deg: float
    length_m: float
    width_m: float
    touchdown_zone_start_m: float = 150.0  # from the threshold (ICAO Annex 14 TDZ markings)
    touchdown_zone_end_m: float = 900.0


@dataclass(frozen=True)
class Aircraft:
    model: str = "c172x"
    lever_arm_body_m: tuple[float, float, float] = (0.0, 0.0, -1.2)  # antenna vs CG, FRD
    wind_from_deg: float = 0.0
    wind_speed_mps: float = 0.0
    turbulence: str = "none"  # none | light | moderate


@dataclass(frozen=True)
class FlightPlan:
    kind: str
    airspeed_mps: float = 45.0
    altitude_m: float = 100.0  # half-doublet: ellipsoidal height of level flight
    heading_true_deg: float = 0.0
    # half-doublet: (start_s, end_s, elevator_deg) steps, positive = trailing edge down (nose down)
    elevator_steps: tuple[tuple[float, float, float], ...] = ()
    # approach
    runway: Runway | None = None
    glide_path_deg: float = 3.0
    start_distance_m: float = 6000.0
    flare_height_m: float = 8.0


@dataclass(frozen=True)
class Gnss:
    profile: str = "modern"
    rate_hz: float = 1.0
    elevation_mask_deg: float = 5.0
    constellation: str = "nominal-24"  # "seed-appendix-a", or a YUMA almanac / RINEX nav file
    # reference station -> aircraft: RTCM leaves this long after its epoch (processing + datalink)
    correction_latency_s: float = 1.0


@dataclass(frozen=True)
class Imu:
    grade: str = "tactical"
    rate_hz: float = 200.0


@dataclass(frozen=True)
class Nav:
    estimator: str = "ekf"
    dgps_max_age_s: float = 20.0
    gate_sigma: float = 5.0
    mavlink_out: tuple[str, ...] = ("udpout:127.0.0.1:14550",)
    # the reference station's RTCM 3 forwarded on the MAVLink outputs as GPS_RTCM_DATA (for an
    # autopilot that injects corrections into its own receiver); MAVLink parameter NAV_RTCM_FWD
    rtcm_to_mavlink: bool = False
    # after the live run, the nav computer is replayed on the same wires for each of these
    # variants ("<estimator>" or "<estimator>-noaccel", the seed's with/without accelerometers)
    replays: tuple[str, ...] = ()
    # the operation whose alert limits the integrity monitor judges the protection levels
    # against (archytas.contracts.integrity.OPERATIONS: LPV-200, GBAS-CAT-I)
    operation: str = DEFAULT_OPERATION
    # the receivers' code noise from their datasheet (m), a floor under the wire's prStdev;
    # unset: by the receivers' era (nav_computer.tuning: 1.5 m for thesis-1994, none for modern)
    rx_code_sigma_m: float | None = None


@dataclass(frozen=True)
class GnssBridge:
    """The GNSS wires on standard transports (``emulators.gnss_bridge``): the rover's UBX on TCP
    and a pty, the reference station's RTCM 3 on TCP and an NTRIP caster.  Ports: 0 = any free
    port, -1 = that transport off.  ``listen_host`` is loopback unless the user names another
    address.  ``pty_link``: the symlink to the pty (relative paths in the run folder; "" = no
    pty)."""

    enabled: bool = False
    listen_host: str = "127.0.0.1"
    ubx_tcp_port: int = 5101
    rtcm_tcp_port: int = 5102
    ntrip_port: int = 2101
    mountpoint: str = "ARCHYTAS"
    ntrip_user: str = ""
    ntrip_password: str = ""
    pty_link: str = "ttyGNSS0"
    baud: int = 115200


BRIDGE_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def _check_bridge(b: GnssBridge) -> GnssBridge:
    import ipaddress

    if not isinstance(b.enabled, bool):
        raise ConfigError(f"gnss_bridge.enabled = {b.enabled!r} must be true or false")
    if b.listen_host != "localhost":
        try:
            ipaddress.ip_address(b.listen_host)
        except ValueError:
            raise ConfigError(f"gnss_bridge.listen_host = {b.listen_host!r} must be an IP "
                              "address (127.0.0.1 by default; another one only on purpose)"
                              ) from None
    for key in ("ubx_tcp_port", "rtcm_tcp_port", "ntrip_port"):
        v = getattr(b, key)
        if isinstance(v, bool) or not isinstance(v, int) or not -1 <= v <= 65535:
            raise ConfigError(f"gnss_bridge.{key} = {v!r}: a TCP port, 0 = any free port, "
                              "-1 = off")
    if not b.mountpoint or not all(c.isalnum() or c in "_-" for c in b.mountpoint):
        raise ConfigError(f"gnss_bridge.mountpoint = {b.mountpoint!r}: letters, digits, _ and -")
    if b.baud not in BRIDGE_BAUDS:
        raise ConfigError(f"gnss_bridge.baud = {b.baud!r} is not allowed; allowed values: "
                          f"{', '.join(map(str, BRIDGE_BAUDS))}")
    if bool(b.ntrip_user) != bool(b.ntrip_password) or ":" in b.ntrip_user:
        raise ConfigError("gnss_bridge.ntrip_user and ntrip_password: both or neither (no ':' in "
                          "the user)")
    return b


@dataclass(frozen=True)
class Fault:
    target: str
    type: str
    start_s: float
    duration_s: float
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    seed: int
    duration_s: float
    mode: str
    time: TimeSpec
    origin: Site  # tangent-plane origin
    reference_station: StationSite
    aircraft: Aircraft
    flight_plan: FlightPlan
    gnss: Gnss
    imu: Imu
    nav: Nav
    faults: tuple[Fault, ...] = ()
    gnss_bridge: GnssBridge = field(default_factory=GnssBridge)
    source_path: str = ""

    def to_toml_dict(self) -> dict:
        """A plain-dict form (the scenario as run, for the run folder)."""
        from dataclasses import asdict

        d = asdict(self)
        d["time"] = {"start_utc": self.time.start_utc.isoformat(),
                     "utc_offset_h": self.time.utc_offset_h}
        return d


# ---------------------------------------------------------------- parsing helpers


def _need(d: dict, key: str, where: str) -> Any:
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a table")
    if key not in d:
        raise ConfigError(f"{where}: missing required key '{key}'")
    return d[key]


def _choice(value: Any, allowed: tuple[str, ...], key: str) -> str:
    if value not in allowed:
        raise ConfigError(f"{key} = {value!r} is not allowed; allowed values: {', '.join(allowed)}")
    return value


def _number(value: Any, key: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} = {value!r} must be a number")
    v = float(value)
    if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        raise ConfigError(f"{key} = {value!r} is out of range; allowed: {rng}")
    return v


def _build(cls, d: dict, where: str, convert: dict | None = None):
    """Build a dataclass from a table, refusing unknown keys."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be a table")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(sorted(names))}")
    kwargs = {}
    for k, v in d.items():
        kwargs[k] = (convert or {}).get(k, lambda x, _k: x)(v, f"{where}.{k}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _site(d: dict, where: str, cls: type = Site):
    s = _build(cls, d, where)
    _number(s.lat_deg, f"{where}.lat_deg", -90, 90)
    _number(s.lon_deg, f"{where}.lon_deg", -180, 180)
    _number(s.alt_m, f"{where}.alt_m", -500, 20000)
    return s


def _station_site(d: dict) -> StationSite:
    s = _site(d, "reference_station", StationSite)
    _choice(s.observations, BASE_OBSERVATIONS, "reference_station.observations")
    return s


def _tuple3(v, key):
    if not (isinstance(v, list) and len(v) == 3):
        raise ConfigError(f"{key} must be a list of 3 numbers")
    return tuple(_number(x, key) for x in v)


def _steps(v, key):
    if not isinstance(v, list):
        raise ConfigError(f"{key} must be a list of [start_s, end_s, elevator_deg]")
    out = []
    for s in v:
        if not (isinstance(s, list) and len(s) == 3):
            raise ConfigError(f"{key} entries must be [start_s, end_s, elevator_deg]")
        out.append((_number(s[0], key, 0), _number(s[1], key, 0), _number(s[2], key, -25, 25)))
    return tuple(out)


def _strings(v, key):
    if not (isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v)):
        raise ConfigError(f"{key} must be a list of strings")
    return tuple(v)


NOMINAL_CONSTELLATIONS = ("nominal-24", "nominal", "", "seed-appendix-a")


def _constellation_path(value: Any, source: str) -> str:
    """``gnss.constellation``: a nominal name, or a file.  A relative path is resolved against
    the scenario file's folder (against the working directory for a scenario given as a dict),
    never later against a node's working directory (the run folder); the file must exist."""
    if not isinstance(value, str):
        raise ConfigError(f"gnss.constellation = {value!r} must be a name or a file path")
    if value in NOMINAL_CONSTELLATIONS:
        return value
    p = Path(value).expanduser()
    if not p.is_absolute():
        src = Path(source)
        base = src.parent if source != "<dict>" and src.is_file() else Path.cwd()
        p = base / p
    p = p.resolve()
    if not p.is_file():
        names = f"{NOMINAL_CONSTELLATIONS[0]!r}, {NOMINAL_CONSTELLATIONS[-1]!r}"
        raise ConfigError(f"gnss.constellation = {value!r}: no such file ({p}); use {names} "
                          "or a YUMA almanac / RINEX nav file")
    return str(p)


def parse_scenario(raw: dict, source: str = "<dict>") -> Scenario:
    where = Path(source).name
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a table of keys")
    top = {"name", "description", "seed", "duration_s", "mode", "time", "origin",
           "reference_station", "aircraft", "flight_plan", "gnss", "imu", "nav", "faults",
           "gnss_bridge"}
    unknown = sorted(set(raw) - top)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                          f"{', '.join(sorted(top))}")
    t = _need(raw, "time", where)
    if not isinstance(t, dict):
        raise ConfigError("time must be a table (start_utc, utc_offset_h)")
    try:
        start = _dt.datetime.fromisoformat(str(_need(t, "start_utc",
                                                     "time")).replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(f"time.start_utc = {t.get('start_utc')!r} "
                          "is not an ISO-8601 UTC time") from None
    if start.tzinfo is None:
        start = start.replace(tzinfo=_dt.UTC)
    extra_t = sorted(set(t) - {"start_utc", "utc_offset_h"})
    if extra_t:
        raise ConfigError(f"time: unknown key(s) {', '.join(extra_t)}; allowed: start_utc, "
                          f"utc_offset_h")
    time_spec = TimeSpec(start, _number(t.get("utc_offset_h", 0.0), "time.utc_offset_h", -14, 14))
    fp_raw = _need(raw, "flight_plan", where)
    if not isinstance(fp_raw, dict):
        raise ConfigError("flight_plan must be a table")
    fp_raw = dict(fp_raw)
    runway = None
    if "runway" in fp_raw:
        runway = _build(Runway, fp_raw.pop("runway"), "flight_plan.runway")
    fp = _build(FlightPlan, fp_raw, "flight_plan", {"elevator_steps": _steps})
    fp = replace(fp, runway=runway)
    _choice(fp.kind, FLIGHT_PLANS, "flight_plan.kind")
    if fp.kind == "approach" and runway is None:
        raise ConfigError("flight_plan.runway is required when flight_plan.kind = 'approach'")
    ac = _build(Aircraft, raw.get("aircraft", {}), "aircraft", {"lever_arm_body_m": _tuple3})
    _choice(ac.model, AIRCRAFT, "aircraft.model")
    _choice(ac.turbulence, ("none", "light", "moderate"), "aircraft.turbulence")
    gnss = _build(Gnss, raw.get("gnss", {}), "gnss")
    gnss = replace(gnss, constellation=_constellation_path(gnss.constellation, source))
    _choice(gnss.profile, GNSS_PROFILES, "gnss.profile")
    _number(gnss.rate_hz, "gnss.rate_hz", 0.1, 10)
    _number(gnss.elevation_mask_deg, "gnss.elevation_mask_deg", 0, 60)
    _number(gnss.correction_latency_s, "gnss.correction_latency_s", 0, 10)
    imu = _build(Imu, raw.get("imu", {}), "imu")
    _choice(imu.grade, IMU_GRADES, "imu.grade")
    _number(imu.rate_hz, "imu.rate_hz", 100, 400)
    nav = _build(Nav, raw.get("nav", {}), "nav", {"mavlink_out": _strings, "replays": _strings})
    _choice(nav.estimator, ESTIMATORS, "nav.estimator")
    for variant in nav.replays:
        _choice(variant, REPLAY_VARIANTS, "nav.replays[]")
    _choice(nav.operation, tuple(OPERATIONS), "nav.operation")
    if not isinstance(nav.rtcm_to_mavlink, bool):
        raise ConfigError(f"nav.rtcm_to_mavlink = {nav.rtcm_to_mavlink!r} must be true or false")
    if nav.rx_code_sigma_m is not None:
        _number(nav.rx_code_sigma_m, "nav.rx_code_sigma_m", 0.0, 100.0)
    faults = []
    if not isinstance(raw.get("faults", []), list):
        raise ConfigError("faults must be an array of tables ([[faults]])")
    for i, f in enumerate(raw.get("faults", [])):
        fw = f"faults[{i}]"
        fl = _build(Fault, f, fw)
        _number(fl.start_s, f"{fw}.start_s", 0)
        _number(fl.duration_s, f"{fw}.duration_s", 0)
        faults.append(fl)
    seed = raw.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed = {seed!r} must be a non-negative integer")
    sc = Scenario(
        name=str(_need(raw, "name", where)),
        description=str(raw.get("description", "")),
        seed=seed,
        duration_s=_number(_need(raw, "duration_s", where), "duration_s", 1, 7200),
        mode=_choice(raw.get("mode", "fast"), MODES, "mode"),
        time=time_spec,
        origin=_site(_need(raw, "origin", where), "origin"),
        reference_station=_station_site(_need(raw, "reference_station", where)),
        aircraft=ac,
        flight_plan=fp,
        gnss=gnss,
        imu=imu,
        nav=nav,
        faults=tuple(faults),
        gnss_bridge=_check_bridge(_build(GnssBridge, raw.get("gnss_bridge", {}), "gnss_bridge")),
        source_path=str(source),
    )
    return sc


def available() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    cand = SCENARIO_DIR / f"{name_or_path}.toml"
    if cand.exists():
        return cand
    raise ConfigError(f"scenario {name_or_path!r} not found; available: {', '.join(available())}")


def load_scenario(name_or_path: str) -> Scenario:
    path = scenario_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:  # found by fuzzing: escaped as UnicodeDecodeError
        raise ConfigError(f"{path.name}: not UTF-8 text (TOML is UTF-8): {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path.name}: not valid TOML: {exc}") from None
    return parse_scenario(raw, str(path))


def apply_overrides(sc: Scenario, flags: dict[str, Any] | None = None,
                    env: dict[str, str] | None = None) -> Scenario:
    """Flags beat environment beats file.  ``flags`` uses the ENV_KEYS names (None = not given)."""
    env = os.environ if env is None else env
    values: dict[str, Any] = {}
    for key, var in ENV_KEYS.items():
        if var in env and env[var] != "":
            values[key] = env[var]
    for key, v in (flags or {}).items():
        if key not in ENV_KEYS:
            raise ConfigError(f"unknown override {key!r}; allowed: {', '.join(ENV_KEYS)}")
        if v is not None:
            values[key] = v
    for key, v in values.items():
        if key == "seed":
            try:
                seed = int(v)
            except (TypeError, ValueError):
                raise ConfigError(f"seed = {v!r} must be a non-negative integer") from None
            if seed < 0:
                raise ConfigError(f"seed = {v!r} must be a non-negative integer")
            sc = replace(sc, seed=seed)
        elif key == "duration_s":
            try:
                d = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"duration_s = {v!r} must be a number of seconds") from None
            sc = replace(sc, duration_s=_number(d, "duration_s", 1, 7200))
        elif key == "mode":
            sc = replace(sc, mode=_choice(v, MODES, "mode"))
        elif key == "gnss.profile":
            sc = replace(sc, gnss=replace(sc.gnss, profile=_choice(v, GNSS_PROFILES,
                                                                   "gnss.profile")))
        elif key == "reference_station.observations":
            sc = replace(sc, reference_station=replace(
                sc.reference_station, observations=_choice(
                    v, BASE_OBSERVATIONS, "reference_station.observations")))
        elif key == "imu.grade":
            sc = replace(sc, imu=replace(sc.imu, grade=_choice(v, IMU_GRADES, "imu.grade")))
        elif key == "nav.estimator":
            sc = replace(sc, nav=replace(sc.nav, estimator=_choice(v, ESTIMATORS, "nav.estimator")))
        elif key == "gnss_bridge.enabled":
            text = str(v).lower() if not isinstance(v, bool) else ("true" if v else "false")
            if text not in _TRUE + _FALSE:
                raise ConfigError(f"gnss_bridge.enabled = {v!r}; allowed values: "
                                  f"{', '.join(_TRUE + _FALSE)}")
            sc = replace(sc, gnss_bridge=replace(sc.gnss_bridge, enabled=text in _TRUE))
        elif key == "gnss_bridge.listen_host":
            sc = replace(sc, gnss_bridge=_check_bridge(replace(sc.gnss_bridge,
                                                               listen_host=str(v))))
    return sc


# ---------------------------------------------------------------- writing (the scenario as run)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _inline_table(d: dict) -> str:
    return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in d.items()) + "}"


def dump_scenario_toml(sc: Scenario, header: str = "") -> str:
    """TOML text that ``parse_scenario`` reads back into an equal Scenario (round-trip tested)."""
    d = sc.to_toml_dict()
    d.pop("source_path", None)
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    tables = {}
    for k, v in d.items():
        if isinstance(v, dict):
            tables[k] = v
        elif k == "faults":
            continue
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, table in tables.items():
        runway = table.pop("runway", None) if name == "flight_plan" else None
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in table.items():
            if v is None:  # TOML has no null: an unset optional key is left out (its default)
                continue
            lines.append(f"{k} = {_toml_value(v)}")
        if runway:
            lines.append("")
            lines.append(f"[{name}.runway]")
            for k, v in runway.items():
                lines.append(f"{k} = {_toml_value(v)}")
    for f in d.get("faults", []):
        lines.append("")
        lines.append("[[faults]]")
        for k, v in f.items():
            lines.append(f"{k} = {_inline_table(v) if isinstance(v, dict) else _toml_value(v)}")
    return "\n".join(lines) + "\n"
