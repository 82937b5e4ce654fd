"""Fault contract: what a fault is, the catalogue of kinds with typed parameters, the versioned
JSON command codec on ``keys.FAULT_CMD``, the scenario-timeline reader, and the MAVLink
``MAV_CMD_INJECT_FAILURE`` mapping (docs/faults.md is the human-readable version of this file).

A fault is ``target`` (a device or link), ``kind`` (called ``type`` in JSON, TOML and MAVLink's
vocabulary), ``start_s`` (simulation seconds since scenario start; ``None`` = "now", the time at
which the receiving node processes the command), ``duration_s`` (0 = until cleared) and
``params`` (typed per kind, defaults filled in, unknown keys refused).

The kinds borrow MAVLink's ``FAILURE_TYPE`` vocabulary where it fits (``off``, ``stuck``,
``garbage``, ``slow``, ``delayed``, ``intermittent``; MAVLink's ``wrong`` maps onto the specific
kinds ``spoofing`` / ``accel_bias_step`` / ``gyro_bias_step``), plus the specific kinds of the
fault catalogue (docs/faults.md).

Command JSON, version 1 (UTF-8, one command per Zenoh sample, at most ``MAX_COMMAND_BYTES``)::

    {"v": 1, "action": "inject", "source": "cli",
     "fault": {"id": "f1", "target": "imu_can", "type": "accel_bias_step",
               "start_s": 12.0, "duration_s": 10.0, "params": {"axis": "x", "bias_mps2": 0.5}}}
    {"v": 1, "action": "clear", "id": "f1"}
    {"v": 1, "action": "clear", "target": "imu_can", "type": "accel_bias_step"}   # type optional
    {"v": 1, "action": "clear_all"}

A clear may carry ``start_s`` (when it takes effect; default "now").  An inject whose id is
already known replaces that fault (MAVLink re-injection of the same unit does this).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from archytas.scenario import ConfigError

COMMAND_VERSION = 1
MAX_COMMAND_BYTES = 65_536
MAX_PARAMS = 32
ACTIONS = ("inject", "clear", "clear_all")


class FaultError(ConfigError):
    """A fault or fault command that is not valid; the message names the key and what is allowed."""


# ------------------------------------------------------------------------------- targets

TARGETS: dict[str, str] = {
    "gps_receiver": "the rover GNSS receiver (UBX on Zenoh)",
    "reference_station": "the DGPS reference station receiver (RTCM 3 on Zenoh)",
    "constellation": "the space segment: seen by both receivers alike (satellite clock, ephemeris, "
                     "SA, ionosphere)",
    "dgps_link": "the RTCM 3 corrections link from the reference station",
    "imu_can": "the IMU/inclinometer device on CAN",
    "can_bus": "the CAN bus between the IMU and the nav computer",
    "zenoh": "the Zenoh network (router, links of one node)",
    "nav_computer": "the navigation computer process",
    "recorder": "the wire recorder process",
    "ground_station": "the ground station process",
}

# Which targets each node applies (FaultBoard's default ``targets``).  Space-segment faults go to
# both receivers so that both see the same realisation, as common errors must be.
NODE_TARGETS: dict[str, tuple[str, ...]] = {
    "gps_receiver": ("gps_receiver", "constellation", "zenoh"),
    "reference_station": ("reference_station", "constellation", "dgps_link", "zenoh"),
    "imu_can": ("imu_can", "can_bus"),
    "nav_computer": ("nav_computer", "zenoh"),
    "launcher": ("nav_computer", "gps_receiver", "reference_station", "imu_can", "recorder",
                 "ground_station", "zenoh"),
}

PROCESS_TARGETS = ("nav_computer", "gps_receiver", "reference_station", "imu_can", "recorder",
                   "ground_station")
ZENOH_NODES = ("flight_dynamics", "gps_receiver", "reference_station", "imu_can", "nav_computer",
               "recorder", "ground_station")

GNSS_DEVICES = ("gps_receiver", "reference_station")
DEVICES = ("gps_receiver", "reference_station", "imu_can")
SENSORS = ("all", "accel", "gyro", "incl", "heading")
AXES = ("x", "y", "z", "all")
REQUIRED = object()  # a ParamSpec default meaning "must be given"


# ------------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: str  # "float" | "int" | "bool" | "choice"
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    only_targets: tuple[str, ...] = ()  # non-default values allowed only for these targets

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        if self.type == "choice":
            rng = "|".join(self.choices)
        elif self.type == "bool":
            rng = "true|false"
        else:
            lo = "-inf" if self.lo is None else _fmt(self.lo)
            hi = "inf" if self.hi is None else _fmt(self.hi)
            rng = f"[{lo}, {hi}]"
        dflt = "required" if self.required else f"default {_fmt(self.default)}"
        return f"{self.name} ({self.type} {rng}, {dflt}): {self.doc}"

    def check(self, value: Any, where: str, coerce: bool = False) -> Any:
        """Validated value; raises FaultError naming ``where`` and what is allowed."""
        if coerce and isinstance(value, str):
            value = _coerce(value, self, where)
        if self.type == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise FaultError(f"{where} = {value!r} is not allowed; allowed values: "
                                 f"{', '.join(self.choices)}")
            return value
        if self.type == "bool":
            if not isinstance(value, bool):
                raise FaultError(f"{where} = {value!r} must be true or false")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FaultError(f"{where} = {value!r} must be "
                             f"a{'n integer' if self.type == 'int' else ' number'}")
        if self.type == "int":
            if isinstance(value, float):
                if not (math.isfinite(value) and value.is_integer()):
                    raise FaultError(f"{where} = {value!r} must be an integer")
                value = int(value)
        else:
            value = float(value)
        if isinstance(value, float) and not math.isfinite(value):
            raise FaultError(f"{where} = {value!r} must be finite")
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise FaultError(f"{where} = {value!r} is out of range; allowed: "
                             f"[{_fmt(self.lo)}, {_fmt(self.hi)}]")
        return value


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v)) if abs(v) >= 1 or v == 0 else repr(v)
    return str(v)


def _coerce(text: str, spec: ParamSpec, where: str) -> Any:
    t = text.strip()
    if spec.type == "choice":
        return t
    if spec.type == "bool":
        low = t.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise FaultError(f"{where} = {text!r} must be true or false")
    try:
        return int(t, 0) if spec.type == "int" else float(t)
    except ValueError:
        raise FaultError(f"{where} = {text!r} must be "
                         f"a{'n integer' if spec.type == 'int' else ' number'}") from None


def _f(name, default, doc, lo=None, hi=None, only=()):
    return ParamSpec(name, "float", default, doc, lo, hi, only_targets=only)


def _i(name, default, doc, lo=None, hi=None, only=()):
    return ParamSpec(name, "int", default, doc, lo, hi, only_targets=only)


def _b(name, default, doc):
    return ParamSpec(name, "bool", default, doc)


def _c(name, default, choices, doc, only=()):
    return ParamSpec(name, "choice", default, doc, choices=tuple(choices), only_targets=only)


# ------------------------------------------------------------------------------- catalogue

@dataclass(frozen=True)
class KindSpec:
    kind: str
    group: str  # "device" | "gnss" | "dgps" | "imu" | "can" | "zenoh" | "process"
    targets: tuple[str, ...]
    params: tuple[ParamSpec, ...]
    doc: str
    applied_by: str  # where it is implemented (the hook documented in docs/faults.md)

    def param(self, name: str) -> ParamSpec:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params if not p.required}


_PRN = _i("prn", REQUIRED, "satellite PRN", 1, 32)
_SENSOR_IMU = _c("sensor", "all", SENSORS, "which IMU sensor (imu_can only; GNSS devices: all)",
                 only=("imu_can",))
_AXIS = _c("axis", "all", AXES, "body axis (FRD); all = every axis")
_PROB = _f("probability", 0.1, "per-frame probability", 0.0, 1.0)

CATALOGUE: dict[str, KindSpec] = {k.kind: k for k in (
    # --- MAVLink FAILURE_TYPE vocabulary, on devices
    KindSpec("off", "device", DEVICES, (_SENSOR_IMU,),
             "device (or one IMU sensor) silent",
             "link shim (sensor=all) / IMU emulator (one sensor)"),
    KindSpec("stuck", "device", GNSS_DEVICES, (),
             "measurements frozen at their value at fault start, time tags advancing",
             "GNSS emulator"),
    KindSpec("garbage", "device", DEVICES, (_SENSOR_IMU,),
             "GNSS: frames replaced by random bytes; IMU: random in-range values with valid CRC",
             "link shim (GNSS) / IMU emulator"),
    KindSpec("slow", "device", DEVICES + ("dgps_link",),
             (_i("rate_divisor", 5, "keep one output epoch in N", 2, 10_000),),
             "output rate divided by rate_divisor (whole epochs kept)", "link shim"),
    KindSpec("delayed", "device", DEVICES + ("dgps_link", "can_bus"),
             (_f("delay_s", 0.5, "added latency, sim s", 0.0, 60.0),),
             "every output delivered delay_s late (order kept)", "link shim"),
    KindSpec("intermittent", "device", DEVICES + ("dgps_link", "can_bus"),
             (_f("on_s", 1.0, "working time per cycle, sim s", 0.001, 3600.0),
              _f("off_s", 1.0, "silent time per cycle, sim s (each cycle starts off)",
                 0.001, 3600.0)),
             "output alternately off for off_s and on for on_s", "link shim"),
    # --- GNSS (space segment or one receiver)
    KindSpec("sat_clock_step", "gnss", ("constellation",) + GNSS_DEVICES,
             (_PRN, _f("step_m", 30.0,
                       "range error added to code and carrier, m (+ = longer)", -1e6, 1e6)),
             "one satellite's clock steps (RAIM test)", "GNSS emulator: pseudorange model"),
    KindSpec("sat_clock_ramp", "gnss", ("constellation",) + GNSS_DEVICES,
             (_PRN, _f("rate_mps", 1.0, "range error growth, m/s (+ = longer)", -1e4, 1e4)),
             "one satellite's clock ramps: error = rate_mps * (t - start)",
             "GNSS emulator: pseudorange model"),
    KindSpec("bad_ephemeris", "gnss", ("constellation",),
             (_PRN, _f("radial_m", 0.0, "broadcast minus true orbit, radial, m", -1e5, 1e5),
              _f("along_m", 100.0, "along-track, m", -1e5, 1e5),
              _f("cross_m", 0.0, "cross-track, m", -1e5, 1e5)),
             "broadcast ephemeris of one satellite wrong; the satellite itself flies true",
             "emitters of broadcast ephemeris (RTCM 1019, rover's own fix)"),
    KindSpec("sky_mask", "gnss", GNSS_DEVICES,
             (_c("mode", "lowest", ("lowest", "sector"),
                 "mask the N lowest satellites, or a sector"),
              _i("n", 2, "mode=lowest: how many", 1, 32),
              _f("az_from_deg", 0.0, "mode=sector: azimuth from (clockwise)", 0.0, 360.0),
              _f("az_to_deg", 90.0, "mode=sector: azimuth to", 0.0, 360.0),
              _f("max_elev_deg", 90.0, "mode=sector: masked below this elevation", 0.0, 90.0),
              _c("frame", "enu", ("enu", "body"),
                 "azimuths true (enu) or from the nose (body: wing shadow)")),
             "satellites hidden (terrain, wing shadowing in a bank)", "GNSS emulator: visibility"),
    KindSpec("sa_toggle", "gnss", ("constellation",),
             (_b("enabled", True, "SA on (true) or off (false) while the fault lasts"),),
             "Selective Availability switched on or off mid-flight", "GNSS emulator: SA model"),
    KindSpec("iono_storm", "gnss", ("constellation",),
             (_f("scale", 5.0, "factor on the ionospheric delay", 0.0, 100.0),),
             "ionospheric storm: delay scaled", "GNSS emulator: ionosphere (seed eq. 2.18-2.24)"),
    KindSpec("iono_gradient", "gnss", ("gps_receiver",),
             (_f("gradient_mm_per_km", 200.0,
                 "horizontal gradient of the vertical ionospheric delay, mm/km "
                 "(GBAS threat model: up to ~400)",
                 0.0, 400.0),
              _f("direction_deg", 0.0, "azimuth toward which the delay grows, deg from true north",
                 0.0, 360.0)),
             "ionospheric front over the baseline: the rover sees a vertical delay growing by the "
             "gradient "
             "with its distance from the reference station (x obliquity), the station does not",
             "rover emulator: ionosphere"),
    KindSpec("multipath_burst", "gnss", GNSS_DEVICES,
             (_f("sigma_m", 5.0, "extra code error sigma, m (carrier: sigma/100)", 0.0, 1000.0),
              _i("prn", 0, "satellite PRN, 0 = all", 0, 32)),
             "multipath burst at one receiver", "GNSS emulator: receiver noise"),
    KindSpec("cycle_slip", "gnss", GNSS_DEVICES,
             (_i("prn", 0, "satellite PRN, 0 = every tracked satellite", 0, 32),
              _f("cycles", 1.0, "the slip, L1 cycles, rounded to the nearest half cycle "
                 "(+ = the phase grows; 0.5 = a half-cycle slip)", -1000.0, 1000.0),
              _f("every_s", 0.0, "0 = once at the fault's start; else again every every_s "
                 "while it lasts (a burst)", 0.0, 3600.0),
              _b("keep_lock", True, "the receiver does not notice: lock time and halfCyc go on "
                 "as before (the hard case); false: lock time restarts, a half-cycle slip waits "
                 "for the next preamble, as the receiver's own slips")),
             "carrier-phase cycle slips at one receiver (the receiver's own slips besides)",
             "GNSS emulator: carrier tracking"),
    KindSpec("jamming", "gnss", GNSS_DEVICES,
             (_f("js_db", 40.0, "jammer-to-signal power ratio at the antenna at the fault's start, "
                 "dB (over the -130 dBm minimum received L1 C/A power)", -30.0, 120.0),
              _f("ramp_db_per_s", 0.0, "J/S change per second while it lasts (+ = an approaching "
                 "jammer)", -50.0, 50.0),
              _f("q", 2.0, "spectral separation coefficient Q: 1 narrowband at the carrier, 1.5 "
                 "matched spread spectrum, 2 broadband noise (Kaplan & Hegarty, Understanding "
                 "GPS 2nd ed., ch. 9)", 0.1, 10.0)),
             "RF interference at one receiver: every satellite's C/N0 falls to the effective "
             "1 / (1/(C/N0) + (J/S)/(Q Rc)); code and carrier noise follow it and a satellite "
             "below the carrier loop's threshold loses lock, the weakest first",
             "GNSS emulator: C/N0, tracking loops and lock"),
    KindSpec("meaconing", "gnss", GNSS_DEVICES,
             (_f("lat_deg", REQUIRED, "the meaconer's antenna latitude, deg", -90.0, 90.0),
              _f("lon_deg", REQUIRED, "its longitude, deg", -180.0, 180.0),
              _f("alt_m", 0.0, "its height over the ellipsoid, m", -500.0, 20000.0),
              _f("delay_us", 5.0, "its receive-to-transmit delay, microseconds", 0.0, 1000.0)),
             "the real signals received at another place and rebroadcast, stronger and later: "
             "the receiver reacquires on them and measures the meaconer's ranges plus the path "
             "meaconer -> antenna and the delay (its solution: the meaconer's position, its "
             "clock late); lock lost at the start and at the end",
             "GNSS emulator: ranging geometry"),
    KindSpec("week_rollover", "gnss", ("gps_receiver",),
             (_i("weeks", 1024, "weeks SUBTRACTED from the GPS week the receiver reports (1024: "
                 "it resolved the broadcast 10-bit week in the previous era, as receivers did at "
                 "the rollover of 6 April 2019)", -8192, 8192),),
             "the receiver's week resolution wrong: RXM-RAWX and NAV-TIMEGPS week and the "
             "NAV-PVT date off by that many weeks; time of week, measurements and the broadcast "
             "subframes (10-bit week) as before",
             "GNSS emulator: the rover's UBX encoder"),
    KindSpec("leap_second", "gnss", ("gps_receiver",),
             (_i("step_s", 1, "seconds ADDED to GPS - UTC (+1: a leap second inserted, -1: one "
                 "deleted)", -2, 2),),
             "a UTC leap second at the fault's start: the rover's GPS - UTC (RXM-RAWX and "
             "NAV-TIMEGPS leapS, AID-HUI and subframe 4 page 18 UTC parameters) steps and its "
             "NAV-PVT UTC time with it; GPS time, measurements and fix unchanged",
             "GNSS emulator: the rover's UBX encoder"),
    KindSpec("rx_clock_jump", "gnss", GNSS_DEVICES,
             (_f("jump_s", 1e-3, "receiver clock bias step, s (u-blox resets by whole ms)",
                 -1.0, 1.0),),
             "receiver clock jumps (persists while active; reverted at the fault end if "
             "duration > 0)",
             "GNSS emulator: receiver clock (seed eq. 2.26-2.30)"),
    KindSpec("spoofing", "gnss", ("gps_receiver",),
             (_f("offset_e_m", 0.0, "initial false offset east, m", -1e5, 1e5),
              _f("offset_n_m", 0.0, "initial false offset north, m", -1e5, 1e5),
              _f("offset_u_m", 0.0, "initial false offset up, m", -1e5, 1e5),
              _f("rate_e_mps", 0.5, "offset growth east, m/s", -100.0, 100.0),
              _f("rate_n_mps", 0.0, "offset growth north, m/s", -100.0, 100.0),
              _f("rate_u_mps", 0.0, "offset growth up, m/s", -100.0, 100.0),
              _f("max_offset_m", 1000.0, "offset magnitude cap, m", 0.0, 1e6)),
             "consistent false position, growing slowly", "rover emulator: antenna position"),
    # --- DGPS link / station
    KindSpec("corrections_stale", "dgps", ("dgps_link",), (),
             "corrections stop (every RTCM frame dropped)", "link shim on the RTCM publisher"),
    KindSpec("corrections_delayed", "dgps", ("dgps_link",),
             (_f("delay_s", 5.0, "added latency, sim s", 0.0, 120.0),),
             "corrections arrive late", "link shim on the RTCM publisher"),
    KindSpec("corrections_corrupt", "dgps", ("dgps_link",),
             (_f("probability", 1.0, "per-frame probability", 0.0, 1.0),
              _i("n_bits", 1, "bits flipped per corrupted frame", 1, 64)),
             "RTCM frames with flipped bits (CRC-24Q fails)", "link shim on the RTCM publisher"),
    KindSpec("wrong_station_position", "dgps", ("reference_station",),
             (_f("de_m", 0.0, "east error of the broadcast ARP, m", -1e4, 1e4),
              _f("dn_m", 10.0, "north, m", -1e4, 1e4),
              _f("du_m", 0.0, "up, m", -1e4, 1e4)),
             "RTCM 1005 announces a wrong station position (measurements from the true one)",
             "reference station emulator: 1005 encoder"),
    # --- IMU (device model)
    KindSpec("accel_bias_step", "imu", ("imu_can",),
             (_c("axis", "x", AXES, "body axis (FRD)"),
              _f("bias_mps2", 0.5, "bias step, m/s^2", -100.0, 100.0)),
             "accelerometer bias step", "IMU emulator (ImuFaultApplier)"),
    KindSpec("gyro_bias_step", "imu", ("imu_can",),
             (_c("axis", "x", AXES, "body axis (FRD)"),
              _f("bias_radps", 0.01, "bias step, rad/s", -5.0, 5.0)),
             "gyro bias step", "IMU emulator (ImuFaultApplier)"),
    KindSpec("stuck_axis", "imu", ("imu_can",),
             (_c("sensor", "accel", SENSORS, "which sensor"), _AXIS),
             "output frozen at its value at fault start", "IMU emulator (ImuFaultApplier)"),
    KindSpec("spikes", "imu", ("imu_can",),
             (_c("sensor", "accel", ("accel", "gyro"), "which sensor"), _AXIS,
              _f("rate_hz", 1.0, "mean spikes per second (Poisson)", 0.0, 400.0),
              _f("accel_mps2", 50.0, "spike amplitude (sign random), m/s^2", 0.0, 160.0),
              _f("gyro_radps", 2.0, "spike amplitude (sign random), rad/s", 0.0, 8.0)),
             "single-sample spikes", "IMU emulator (ImuFaultApplier)"),
    KindSpec("noise_increase", "imu", ("imu_can",),
             (_c("sensor", "all", ("all", "accel", "gyro"), "which sensor"),
              _f("factor", 10.0, "white-noise sigma multiplier", 0.0, 1e4)),
             "white noise scaled", "IMU emulator (ImuFaultApplier)"),
    KindSpec("scale_error", "imu", ("imu_can",),
             (_c("sensor", "accel", ("accel", "gyro"), "which sensor"), _AXIS,
              _f("scale_ppm", 10_000.0, "scale-factor error, ppm (+ = reads high)", -1e6, 1e6)),
             "scale-factor error", "IMU emulator (ImuFaultApplier)"),
    # --- CAN link
    KindSpec("frame_loss", "can", ("can_bus",),
             (_PROB, _i("burst_frames", 1, "frames lost per loss event", 1, 10_000)),
             "frames lost at random, in bursts", "FaultyCanSender"),
    KindSpec("corruption", "can", ("can_bus",),
             (_PROB, _i("n_bits", 1, "bits flipped per corrupted frame", 1, 64)),
             "data bits flipped (the frame CRC then fails)", "FaultyCanSender"),
    KindSpec("jitter", "can", ("can_bus",),
             (_f("max_delay_s", 0.005, "uniform extra latency in [0, max], sim s", 0.0, 10.0),),
             "random latency per frame (may reorder)", "FaultyCanSender"),
    KindSpec("duplication", "device", ("gps_receiver", "reference_station", "dgps_link", "can_bus"),
             (_f("probability", 0.1, "per-frame probability that it arrives twice", 0.0, 1.0),),
             "a frame delivered twice, back to back: on CAN a transmitter's retransmission after "
             "an error only some receivers flagged (ISO 11898's inconsistent message duplicates, "
             "Rufino et al. 1998), on Zenoh a publisher's retransmission the subscriber had "
             "already received; the receivers must not take it twice",
             "CAN link shim / Zenoh link shim"),
    KindSpec("reordering", "device", ("can_bus", "gps_receiver", "reference_station", "dgps_link"),
             (_PROB, _i("depth", 1, "frames a held frame waits behind", 1, 64)),
             "a frame overtaken by the next depth frames: on CAN a transmitter's frame queued "
             "behind later ones (a priority inversion in its controller), on Zenoh a sample "
             "delivered after later ones (a best-effort or multi-path route: zenoh keeps order "
             "per publisher only on one reliable link); the receivers must not fuse an epoch "
             "out of time order", "FaultyCanSender / Zenoh link shim"),
    KindSpec("bus_off", "can", ("can_bus",), (), "the IMU's controller bus-off: silence",
             "FaultyCanSender"),
    KindSpec("babbling", "can", ("can_bus",),
             (_i("arbitration_id", 0x000,
                 "11-bit id of the babbler (0 = highest priority)", 0, 0x7FF),
              _f("rate_hz", 5000.0, "babble frames per sim second", 1.0, 20_000.0),
              _b("starve", True, "lower-priority frames lost while the babbler saturates the bus")),
             "babbling node floods a high-priority id", "FaultyCanSender"),
    KindSpec("counter_reset", "can", ("imu_can", "can_bus"), (),
             "rolling counter restarts at 0 at fault start (CRC recomputed)", "FaultyCanSender"),
    # --- Zenoh
    KindSpec("partition", "zenoh", ("zenoh",),
             (_c("node", REQUIRED, ZENOH_NODES, "the node cut off from the bus"),),
             "one node's data links cut both ways (clock acks excepted)",
             "FaultyPublisher / PartitionGate"),
    KindSpec("router_restart", "zenoh", ("zenoh",),
             (_f("down_s", 2.0, "router down time, wall s", 0.0, 60.0),),
             "the Zenoh router killed and restarted", "launcher supervisor"),
    # --- processes
    KindSpec("process_kill", "process", PROCESS_TARGETS,
             (_c("signal", "SIGKILL", ("SIGKILL", "SIGTERM"), "how it dies"),
              _f("restart_after_s", 1.0, "restart delay, wall s; -1 = stays dead", -1.0, 600.0)),
             "process killed (and restarted: warm start from the wires alone)",
             "launcher supervisor"),
    KindSpec("bad_credentials", "process", PROCESS_TARGETS, (),
             "the process logs in to the Zenoh router with a wrong password at every (re)start "
             "inside the fault's window (a rotated or mistyped secret); the router's access "
             "control refuses it and the node must fail with that reason, not hang",
             "launcher (the child's ARCHYTAS_ZENOH_PASSWORD)"),
)}

KINDS = tuple(CATALOGUE)

# the Python-side kind names the link shims treat as aliases of generic behaviours
LINK_ALIASES = {"corrections_stale": "off", "corrections_delayed": "delayed",
                "corrections_corrupt": "corruption"}


# ------------------------------------------------------------------------------- the fault

@dataclass(frozen=True, eq=True)
class FaultSpec:
    """One validated fault (params complete, defaults filled, read-only)."""

    fault_id: str
    target: str
    kind: str
    start_s: float | None  # sim s since scenario start; None = when processed
    duration_s: float  # 0 = until cleared
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    source: str = "api"  # timeline | cli | mavlink | api

    __hash__ = None  # type: ignore[assignment]  # params is a mapping

    def to_json_dict(self) -> dict[str, Any]:
        return {"id": self.fault_id, "target": self.target, "type": self.kind,
                "start_s": self.start_s, "duration_s": self.duration_s, "params": dict(self.params)}


# The CAN link shim holds a delayed frame until it is due (archytas/faults/can_link.py); it can
# hold CAN_MAX_HOLD_S of the fastest IMU's frames (400 Hz x 7 frames) without dropping one.  A
# single CAN delay or jitter is therefore limited to CAN_MAX_DELAY_S, so that one delay and one
# jitter at their maxima (20 s) fit; a CAN gateway that buffers longer than 10 s is a dead link
# (use off / bus_off).  Other links (GNSS, DGPS) hold whole epochs, a few a second: no limit.
CAN_MAX_DELAY_S = 10.0
CAN_MAX_HOLD_S = 25.0
_CAN_TARGETS = ("imu_can", "can_bus")
_CAN_LATENCY_PARAMS = {"delayed": "delay_s", "jitter": "max_delay_s"}


def _check_can_latency(target: str, kind: str, params: Mapping[str, Any], where: str) -> None:
    name = _CAN_LATENCY_PARAMS.get(kind)
    if name is None or target not in _CAN_TARGETS:
        return
    v = float(params[name])
    if v > CAN_MAX_DELAY_S:
        raise FaultError(
            f"{where}.params.{name} = {v!r} is above {CAN_MAX_DELAY_S:g} s for target {target}: "
            f"the CAN link shim holds at most {CAN_MAX_HOLD_S:g} s of frames at 400 Hz without "
            "losing one (a longer outage is off / bus_off)")


def validate_fault(target: Any, kind: Any, start_s: Any = None, duration_s: Any = 0.0,
                   params: Mapping[str, Any] | None = None, fault_id: str = "", source: str = "api",
                   where: str = "fault", coerce: bool = False) -> FaultSpec:
    """A checked ``FaultSpec``; raises FaultError naming the key and the allowed values.

    ``coerce``: parameter values given as strings (the CLI's ``k=v``) are converted per type.
    """
    if not isinstance(kind, str) or kind not in CATALOGUE:
        raise FaultError(f"{where}.type = {kind!r} is not a fault kind; "
                         f"allowed: {', '.join(KINDS)}")
    spec = CATALOGUE[kind]
    if not isinstance(target, str) or target not in spec.targets:
        raise FaultError(f"{where}.target = {target!r} is not allowed for type {kind!r}; "
                         f"allowed: {', '.join(spec.targets)}")
    if start_s is not None:
        start_s = ParamSpec("start_s", "float", 0.0, "", 0.0, 1e7).check(start_s,
                                                                         f"{where}.start_s", coerce)
    duration_s = ParamSpec("duration_s", "float", 0.0, "", 0.0, 1e7).check(
        0.0 if duration_s is None else duration_s, f"{where}.duration_s", coerce)
    params = {} if params is None else params
    if not isinstance(params, Mapping):
        raise FaultError(f"{where}.params must be a table of key = value")
    allowed = {p.name: p for p in spec.params}
    unknown = sorted(str(k) for k in params if k not in allowed)
    if unknown:
        raise FaultError(f"{where}.params: unknown key(s) {', '.join(unknown)} for type {kind!r}; "
                         f"allowed: {', '.join(allowed) or '(none)'}")
    out: dict[str, Any] = {}
    for name, p in allowed.items():
        key = f"{where}.params.{name}"
        if name in params:
            v = p.check(params[name], key, coerce)
            if p.only_targets and target not in p.only_targets and v != p.default:
                raise FaultError(
                    f"{key} = {v!r} is only allowed for target(s) {', '.join(p.only_targets)}; "
                    f"for {target} leave it at {p.default!r}"
                )
            out[name] = v
        elif p.required:
            raise FaultError(f"{key} is required for type {kind!r} ({p.describe()})")
        else:
            out[name] = p.default
    _check_can_latency(target, kind, out, where)
    if not isinstance(fault_id, str) or len(fault_id) > 128:
        raise FaultError(f"{where}.id must be a string of at most 128 characters")
    return FaultSpec(fault_id or f"{target}.{kind}", target, kind, start_s, duration_s,
                     MappingProxyType(out), source)


# ------------------------------------------------------------------------------- commands

@dataclass(frozen=True)
class FaultCommand:
    action: str  # inject | clear | clear_all
    fault: FaultSpec | None = None  # inject
    fault_id: str | None = None  # clear by id
    target: str | None = None  # clear by target (and kind)
    kind: str | None = None
    start_s: float | None = None  # clear: when (None = now)
    source: str = "api"

    __hash__ = None  # type: ignore[assignment]


def inject(fault: FaultSpec, source: str | None = None) -> FaultCommand:
    return FaultCommand("inject", fault=fault, source=source or fault.source)


def clear(fault_id: str | None = None, target: str | None = None, kind: str | None = None,
          start_s: float | None = None, source: str = "api") -> FaultCommand:
    if fault_id is None and target is None:
        return FaultCommand("clear_all", start_s=start_s, source=source)
    return FaultCommand("clear", fault_id=fault_id, target=target, kind=kind, start_s=start_s,
                        source=source)


def encode_command(cmd: FaultCommand) -> bytes:
    d: dict[str, Any] = {"v": COMMAND_VERSION, "action": cmd.action, "source": cmd.source}
    if cmd.action == "inject":
        assert cmd.fault is not None  # noqa: S101 -- narrows the type; the invariant holds by construction
        d["fault"] = cmd.fault.to_json_dict()
    else:
        for k, v in (("id", cmd.fault_id), ("target", cmd.target), ("type", cmd.kind),
                     ("start_s", cmd.start_s)):
            if v is not None:
                d[k] = v
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def decode_command(payload: bytes | bytearray | memoryview | str) -> FaultCommand:
    """Parse and validate one command; raises FaultError (only) on anything wrong."""
    if isinstance(payload, (bytes, bytearray, memoryview)):
        raw = bytes(payload)
        if len(raw) > MAX_COMMAND_BYTES:
            raise FaultError(f"command is {len(raw)} bytes; at most {MAX_COMMAND_BYTES}")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise FaultError("command is not UTF-8") from None
    elif isinstance(payload, str):
        text = payload
        if len(text) > MAX_COMMAND_BYTES:
            raise FaultError(f"command is longer than {MAX_COMMAND_BYTES} characters")
    else:
        raise FaultError(f"command payload must be bytes, not {type(payload).__name__}")
    try:
        d = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        raise FaultError(f"command is not JSON: {str(exc)[:80]}") from None
    return command_from_dict(d)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def command_from_dict(d: Any) -> FaultCommand:
    if not isinstance(d, dict):
        raise FaultError("command must be a JSON object")
    v = d.get("v")
    if v != COMMAND_VERSION or isinstance(v, bool):
        raise FaultError(f"command v = {v!r} is not supported; allowed: {COMMAND_VERSION}")
    action = d.get("action")
    if action not in ACTIONS:
        raise FaultError(f"command action = {action!r}; allowed: {', '.join(ACTIONS)}")
    source = d.get("source", "zenoh")
    if not isinstance(source, str) or len(source) > 64:
        raise FaultError("command source must be a short string")
    allowed_keys = {"inject": {"v", "action", "source", "fault"},
                    "clear": {"v", "action", "source", "id", "target", "type", "start_s"},
                    "clear_all": {"v", "action", "source", "start_s"}}[action]
    extra = sorted(str(k) for k in d if k not in allowed_keys)
    if extra:
        raise FaultError(f"command ({action}): unknown key(s) {', '.join(extra)}; allowed: "
                         f"{', '.join(sorted(allowed_keys))}")
    if action == "inject":
        f = d.get("fault")
        if not isinstance(f, dict):
            raise FaultError("command fault must be an object {id, target, type, start_s, "
                             "duration_s, params}")
        fx = sorted(str(k) for k in f if k not in ("id", "target", "type", "start_s",
                                                   "duration_s", "params"))
        if fx:
            raise FaultError(f"command fault: unknown key(s) {', '.join(fx)}; "
                             "allowed: id, target, type, start_s, duration_s, params")
        params = f.get("params", {})
        if isinstance(params, dict) and len(params) > MAX_PARAMS:
            raise FaultError(f"command fault.params has {len(params)} keys; at most {MAX_PARAMS}")
        spec = validate_fault(
            f.get("target"),
            f.get("type"),
            f.get("start_s"),
            f.get("duration_s", 0.0),
            params,
            fault_id=f.get("id", ""),
            source=source,
            where="fault",
        )
        return FaultCommand("inject", fault=spec, source=source)
    start = d.get("start_s")
    if start is not None:
        start = ParamSpec("start_s", "float", 0.0, "", 0.0, 1e7).check(start, "start_s")
    if action == "clear_all":
        return FaultCommand("clear_all", start_s=start, source=source)
    fid, target, kind = d.get("id"), d.get("target"), d.get("type")
    if fid is None and target is None:
        raise FaultError("clear needs an id or a target")
    if fid is not None and (not isinstance(fid, str) or len(fid) > 128):
        raise FaultError("clear id must be a string of at most 128 characters")
    if target is not None and (not isinstance(target, str) or target not in TARGETS):
        raise FaultError(f"clear target = {target!r}; allowed: {', '.join(TARGETS)}")
    if kind is not None and (not isinstance(kind, str) or kind not in CATALOGUE):
        raise FaultError(f"clear type = {kind!r}; allowed: {', '.join(KINDS)}")
    return FaultCommand("clear", fault_id=fid, target=target, kind=kind, start_s=start,
                        source=source)


class FaultCommandDecoder:
    """Never raises; counts accepted commands and rejected ones by reason (``.rejected``)."""

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.last_error = ""

    def feed(self, payload: Any) -> FaultCommand | None:
        try:
            cmd = decode_command(payload)
        except FaultError as exc:
            self.last_error = str(exc)
            self.rejected[_reason(self.last_error)] += 1
            return None
        except Exception as exc:  # noqa: BLE001 - policy: never raise; a bug shows as decode_error
            self.last_error = f"{type(exc).__name__}: {exc}"
            self.rejected["decode_error"] += 1
            return None
        self.accepted += 1
        return cmd


# the first key found in a refusal message names its reason (checked in this order)
_REASONS = (
    ("not JSON", "not_json"), ("not UTF-8", "not_utf8"), ("bytes; at most", "too_large"),
    ("longer than", "too_large"), ("command v = ", "bad_version"),
    ("command action = ", "bad_action"), ("unknown key", "unknown_key"),
    (".type = ", "bad_type"), (".target = ", "bad_target"), ("clear target", "bad_target"),
    ("clear type", "bad_type"), ("params", "bad_params"), ("start_s", "bad_time"),
    ("duration_s", "bad_time"),
)


def _reason(msg: str) -> str:
    for key, reason in _REASONS:
        if key in msg:
            return reason
    return "invalid"


# ------------------------------------------------------------------------------- scenario timeline

def timeline_from_scenario(faults: Iterable[Any]) -> tuple[FaultSpec, ...]:
    """``Scenario.faults`` (archytas.scenario.Fault: target, type, start_s, duration_s, params)
    as validated FaultSpecs with ids ``timeline-<i>``; raises FaultError (a ConfigError) naming
    ``faults[i].<key>`` so a bad timeline is refused before anything starts."""
    out = []
    for i, f in enumerate(faults):
        out.append(validate_fault(f.target, f.type, f.start_s, f.duration_s, f.params,
                                  fault_id=f"timeline-{i}", source="timeline",
                                  where=f"faults[{i}]"))
    return tuple(out)


# ------------------------------------------------------------------------------- MAVLink mapping

# MAVLink common.xml enums (values as pymavlink 2.4.50 defines them; checked in tests)
MAV_CMD_INJECT_FAILURE = 420
FAILURE_UNIT = {"SENSOR_GYRO": 0, "SENSOR_ACCEL": 1, "SENSOR_MAG": 2, "SENSOR_BARO": 3,
                "SENSOR_GPS": 4,
                "SENSOR_OPTICAL_FLOW": 5, "SENSOR_VIO": 6, "SENSOR_DISTANCE_SENSOR": 7,
                "SENSOR_AIRSPEED": 8, "SYSTEM_BATTERY": 100, "SYSTEM_MOTOR": 101,
                "SYSTEM_SERVO": 102,
                "SYSTEM_AVOIDANCE": 103, "SYSTEM_RC_SIGNAL": 104, "SYSTEM_MAVLINK_SIGNAL": 105}
FAILURE_TYPE = {"OK": 0, "OFF": 1, "STUCK": 2, "GARBAGE": 3, "WRONG": 4, "SLOW": 5, "DELAYED": 6,
                "INTERMITTENT": 7}
MAV_RESULT = {"ACCEPTED": 0, "TEMPORARILY_REJECTED": 1, "DENIED": 2, "UNSUPPORTED": 3, "FAILED": 4}

# (unit, type) -> (target, kind, params).  Units not listed: UNSUPPORTED.  GPS instance 0 (all)
# and 1 are the rover (the only GPS on the aircraft); instance 2 is the reference station.
# Accel and gyro share one IMU sample on the wire, so slow/delayed/intermittent act on the IMU.
_T = FAILURE_TYPE
MAVLINK_TABLE: dict[tuple[str, str], tuple[str, str, dict[str, Any]]] = {
    ("SENSOR_GPS", "OFF"): ("gps_receiver", "off", {}),
    ("SENSOR_GPS", "STUCK"): ("gps_receiver", "stuck", {}),
    ("SENSOR_GPS", "GARBAGE"): ("gps_receiver", "garbage", {}),
    ("SENSOR_GPS", "WRONG"): ("gps_receiver", "spoofing", {}),
    ("SENSOR_GPS", "SLOW"): ("gps_receiver", "slow", {}),
    ("SENSOR_GPS", "DELAYED"): ("gps_receiver", "delayed", {}),
    ("SENSOR_GPS", "INTERMITTENT"): ("gps_receiver", "intermittent", {}),
    ("SENSOR_ACCEL", "OFF"): ("imu_can", "off", {"sensor": "accel"}),
    ("SENSOR_ACCEL", "STUCK"): ("imu_can", "stuck_axis", {"sensor": "accel", "axis": "all"}),
    ("SENSOR_ACCEL", "GARBAGE"): ("imu_can", "garbage", {"sensor": "accel"}),
    ("SENSOR_ACCEL", "WRONG"): ("imu_can", "accel_bias_step", {}),
    ("SENSOR_ACCEL", "SLOW"): ("imu_can", "slow", {}),
    ("SENSOR_ACCEL", "DELAYED"): ("imu_can", "delayed", {}),
    ("SENSOR_ACCEL", "INTERMITTENT"): ("imu_can", "intermittent", {}),
    ("SENSOR_GYRO", "OFF"): ("imu_can", "off", {"sensor": "gyro"}),
    ("SENSOR_GYRO", "STUCK"): ("imu_can", "stuck_axis", {"sensor": "gyro", "axis": "all"}),
    ("SENSOR_GYRO", "GARBAGE"): ("imu_can", "garbage", {"sensor": "gyro"}),
    ("SENSOR_GYRO", "WRONG"): ("imu_can", "gyro_bias_step", {}),
    ("SENSOR_GYRO", "SLOW"): ("imu_can", "slow", {}),
    ("SENSOR_GYRO", "DELAYED"): ("imu_can", "delayed", {}),
    ("SENSOR_GYRO", "INTERMITTENT"): ("imu_can", "intermittent", {}),
    ("SENSOR_MAG", "OFF"): ("imu_can", "off", {"sensor": "heading"}),
    ("SENSOR_MAG", "STUCK"): ("imu_can", "stuck_axis", {"sensor": "heading", "axis": "all"}),
    ("SENSOR_MAG", "GARBAGE"): ("imu_can", "garbage", {"sensor": "heading"}),
}
_UNIT_NAMES = {v: k for k, v in FAILURE_UNIT.items()}
_TYPE_NAMES = {v: k for k, v in FAILURE_TYPE.items()}
_MAV_UNITS = sorted({u for u, _ in MAVLINK_TABLE})


@dataclass(frozen=True)
class MavlinkFaultRequest:
    """What an INJECT_FAILURE command means here: the MAV_RESULT to answer and the command."""

    result: int  # MAV_RESULT value for COMMAND_ACK
    command: FaultCommand | None
    reason: str = ""

    __hash__ = None  # type: ignore[assignment]


def _instance_index(unit: str, instance: int) -> tuple[str | None, str]:
    """Target for (unit, instance) or (None, why)."""
    if unit == "SENSOR_GPS":
        if instance in (0, 1):
            return "gps_receiver", "gps.1"
        if instance == 2:
            return "reference_station", "gps.2"
        return None, (f"GPS instance {instance} does not exist "
                      "(0 = all = 1 rover, 2 reference station)")
    if instance in (0, 1):
        return "imu_can", f"{unit.split('_')[-1].lower()}.1"
    return None, f"{unit} instance {instance} does not exist (one IMU: 0 or 1)"


def mavlink_to_command(param1: float, param2: float, param3: float = 0.0,
                       start_s: float | None = None) -> MavlinkFaultRequest:
    """MAV_CMD_INJECT_FAILURE(param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance) ->
    a FaultCommand and the COMMAND_ACK result: ACCEPTED (mapped), UNSUPPORTED (unit/type this
    bench does not model), DENIED (invalid parameters, e.g. a non-integer or missing instance).
    Authentication (signing) and the enable switch are the caller's: answer DENIED for those."""
    vals = []
    for p in (param1, param2, param3):
        if (not isinstance(p, (int, float)) or isinstance(p, bool) or not math.isfinite(p)
                or float(p) != int(p)):
            return MavlinkFaultRequest(MAV_RESULT["DENIED"], None,
                                       f"parameter {p!r} is not an integer")
        vals.append(int(p))
    unit_v, type_v, instance = vals
    unit, ftype = _UNIT_NAMES.get(unit_v), _TYPE_NAMES.get(type_v)
    if unit is None or ftype is None:
        return MavlinkFaultRequest(MAV_RESULT["UNSUPPORTED"], None,
                                   f"unknown unit {unit_v} or type {type_v}")
    if unit not in _MAV_UNITS:
        return MavlinkFaultRequest(MAV_RESULT["UNSUPPORTED"], None,
                                   f"FAILURE_UNIT_{unit} is not emulated")
    target, tag = _instance_index(unit, instance)
    if target is None:
        return MavlinkFaultRequest(MAV_RESULT["DENIED"], None, tag)
    fid = f"mavlink.{tag}"
    if ftype == "OK":
        return MavlinkFaultRequest(MAV_RESULT["ACCEPTED"], FaultCommand(
            "clear", fault_id=fid, start_s=start_s, source="mavlink"), "cleared")
    entry = MAVLINK_TABLE.get((unit, ftype))
    if entry is None:
        return MavlinkFaultRequest(MAV_RESULT["UNSUPPORTED"], None,
                                   f"FAILURE_TYPE_{ftype} of {unit} not emulated")
    _, kind, params = entry
    if target == "reference_station" and kind == "spoofing":
        return MavlinkFaultRequest(MAV_RESULT["UNSUPPORTED"], None,
                                   "spoofing applies to the rover only")
    spec = validate_fault(target, kind, start_s, 0.0, params, fault_id=fid, source="mavlink")
    return MavlinkFaultRequest(MAV_RESULT["ACCEPTED"], inject(spec), f"{target} {kind}")


def fault_to_mavlink(fault: FaultSpec) -> tuple[int, int, int] | None:
    """The (FAILURE_UNIT, FAILURE_TYPE, instance) that injects an equivalent fault, if any."""
    instance = 2 if fault.target == "reference_station" else 1
    target = "gps_receiver" if fault.target == "reference_station" else fault.target
    for (unit, ftype), (t, kind, params) in MAVLINK_TABLE.items():
        if t != target or kind != fault.kind:
            continue
        if all(fault.params.get(k) == v for k, v in params.items()):
            if ("sensor" not in params and "sensor" in fault.params
                    and fault.params["sensor"] != "all"):
                continue
            return FAILURE_UNIT[unit], FAILURE_TYPE[ftype], instance
    return None


def describe_kinds() -> str:
    """The catalogue as text (``archytas fault list-kinds``)."""
    lines = []
    for k in CATALOGUE.values():
        lines.append(f"{k.kind}  [{k.group}]  targets: {', '.join(k.targets)}")
        lines.append(f"    {k.doc}; applied by: {k.applied_by}")
        for p in k.params:
            lines.append(f"    - {p.describe()}")
    return "\n".join(lines)
