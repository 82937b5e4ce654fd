"""What a ground-station library asks a vehicle for when it connects, answered honestly.

References: MAVLink common.xml (HOME_POSITION, EXTENDED_SYS_STATE, VFR_HUD, ALTITUDE,
AUTOPILOT_VERSION, MAV_PROTOCOL_CAPABILITY, MAV_CMD_REQUEST_MESSAGE / SET_MESSAGE_INTERVAL /
GET_MESSAGE_INTERVAL) and the microservice pages: "Message Interval Protocol", "Mission Protocol"
(an empty mission: MISSION_REQUEST_LIST -> MISSION_COUNT 0), "Parameter Protocol" (C-cast
encoding).

Identity (HEARTBEAT): ``MAV_TYPE_FIXED_WING`` (the aircraft it navigates), ``MAV_AUTOPILOT_GENERIC``
(not ArduPilot, not PX4: no ground station may read the mode with another autopilot's table).
``custom_mode = MODE_BASE + index`` of the navigation mode in ``MODES`` (init, dgps, standalone,
coasting): ``MODE_BASE`` puts "AR" in the two high bytes, far above any ArduPilot mode number,
so pymavlink / MAVProxy print ``Mode(1095892993)`` rather than an ArduPlane mode name.

Heights: MSL = ellipsoid height - N, N the EGM96 undulation (``archytas.geoid``, the grid the
rover emulator uses for NAV-PVT hMSL).  Without the grid the heights are ellipsoidal and say so
(``Heights.source``; STATUSTEXT once).

Home: the first GNSS epoch with a real fix (the estimator's solution initialised), never moved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav2

MODES = ("init", "dgps", "standalone", "coasting")
MODE_BASE = 0x41520000  # "AR" << 16
VEHICLE_TYPE = mav2.MAV_TYPE_FIXED_WING
AUTOPILOT = mav2.MAV_AUTOPILOT_GENERIC

# What the node implements, and nothing else (AUTOPILOT_VERSION.capabilities):
# MAVLink 2 framing (and signing); COMMAND_INT as well as COMMAND_LONG; parameters as C casts
# (an INT32 travels as the float of its value, ``nav_computer.params``).  No mission items
# (MISSION_INT, MISSION_FLOAT unset: the mission is always empty), no bytewise parameters,
# no FTP, no set-attitude/position targets.
CAPABILITIES = (mav2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mav2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0  # 0.1.0, FIRMWARE_VERSION_TYPE_DEV
UID = int.from_bytes(b"ARCHYTAS", "big")  # one navigation computer per bench

# SET_MESSAGE_INTERVAL / REQUEST_MESSAGE: the messages this node can produce on its own schedule
STREAMABLE = frozenset({
    "HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE",
    "LOCAL_POSITION_NED", "LOCAL_POSITION_NED_COV", "ESTIMATOR_STATUS", "VIBRATION",
    "HOME_POSITION", "EXTENDED_SYS_STATE", "VFR_HUD", "ALTITUDE",
})
# sent on request only (the newest one; GNSS messages come at each epoch, not on a schedule)
REQUESTABLE = STREAMABLE | {"AUTOPILOT_VERSION", "GPS_RAW_INT", "GPS2_RAW"}
# default rates (Hz, sim time) of the messages added for ground-station libraries
DEFAULT_RATES_HZ = {"EXTENDED_SYS_STATE": 1.0, "VFR_HUD": 5.0, "ALTITUDE": 5.0,
                    "HOME_POSITION": 0.2}
MAX_RATE_HZ = 200.0  # SET_MESSAGE_INTERVAL refuses a shorter interval than 5 ms


def message_name(msg_id: float) -> str | None:
    """The name of a MAVLink message id given as a command's float parameter (None: no such)."""
    if not math.isfinite(msg_id) or msg_id != int(msg_id):
        return None
    cls = mav2.mavlink_map.get(int(msg_id))
    return None if cls is None else cls.msgname


def message_id(name: str) -> int:
    return int(getattr(mav2, f"MAVLINK_MSG_ID_{name}"))


def custom_mode(mode: str) -> int:
    return MODE_BASE + MODES.index(mode)


def mode_name(custom: int) -> str | None:
    """The navigation mode of a HEARTBEAT custom_mode (None: not one of ours)."""
    i = custom - MODE_BASE
    return MODES[i] if 0 <= i < len(MODES) else None


class Heights:
    """Ellipsoid -> MSL heights with the EGM96 grid (``archytas.geoid``)."""

    def __init__(self) -> None:
        from archytas.geoid import GeoidGrid, GeoidUnavailable, load_default

        self.grid: GeoidGrid | None
        try:
            self.grid = load_default()
            self.source = "EGM96"
            self.error = ""
        except (GeoidUnavailable, OSError, ValueError) as exc:
            self.grid = None
            self.source = "ellipsoid"
            self.error = str(exc)

    def msl_m(self, h_ellipsoid_m: float, lat_deg: float, lon_deg: float) -> float:
        if self.grid is None or not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            return h_ellipsoid_m
        return self.grid.msl_height_m(h_ellipsoid_m, lat_deg, lon_deg)


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    ned_m: tuple[float, float, float]  # from the scenario origin
    sim_t_s: float


@dataclass(frozen=True)
class Interval:
    """A SET_MESSAGE_INTERVAL decision: the MAV_RESULT and the rate now in force (Hz, 0 = off;
    None = the default)."""

    result: int
    rate_hz: float | None = None


def interval_decision(name: str | None, interval_us: float) -> Interval:
    """MAVLink's Message Interval Protocol: param2 = -1 disables, 0 restores the default, > 0 is
    the interval in microseconds."""
    if name is None:
        return Interval(mav2.MAV_RESULT_DENIED)  # not a message id at all: invalid parameter
    if name not in STREAMABLE:
        return Interval(mav2.MAV_RESULT_UNSUPPORTED)
    if not math.isfinite(interval_us):
        return Interval(mav2.MAV_RESULT_DENIED)
    if interval_us == -1:
        return Interval(mav2.MAV_RESULT_ACCEPTED, 0.0)
    if interval_us == 0:
        return Interval(mav2.MAV_RESULT_ACCEPTED, None)
    if interval_us < 1e6 / MAX_RATE_HZ:
        return Interval(mav2.MAV_RESULT_DENIED)
    return Interval(mav2.MAV_RESULT_ACCEPTED, 1e6 / interval_us)


def autopilot_version(mav):
    return mav.autopilot_version_encode(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, UID)


def home_position(mav, home: Home, t_us: int):
    n, e, d = home.ned_m
    return mav.home_position_encode(
        _deg7(home.lat_deg, 90), _deg7(home.lon_deg, 180), _mm(home.alt_msl_m), n, e, d,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us)


def extended_sys_state(mav):
    # nothing on board says whether the wheels carry weight: both states undefined
    return mav.extended_sys_state_encode(mav2.MAV_VTOL_STATE_UNDEFINED,
                                         mav2.MAV_LANDED_STATE_UNDEFINED)


def vfr_hud(mav, ground_speed_mps: float, heading_deg: float, alt_msl_m: float,
            climb_mps: float):
    # no air-data sensor and no throttle on this bench: airspeed NaN, throttle 0
    return mav.vfr_hud_encode(math.nan, float(ground_speed_mps),
                              int(round(heading_deg)) % 360, 0, float(alt_msl_m),
                              float(climb_mps))


def altitude(mav, t_us: int, alt_msl_m: float, up_origin_m: float, home: Home | None):
    rel = math.nan if home is None else alt_msl_m - home.alt_msl_m
    # monotonic: the MSL estimate itself (no barometer to hold it); terrain, clearance unknown
    return mav.altitude_encode(t_us, float(alt_msl_m), float(alt_msl_m), float(up_origin_m),
                               float(rel), math.nan, math.nan)


def _deg7(x: float, lim: int) -> int:
    v = int(round(x * 1e7))
    return max(-lim * 10**7, min(lim * 10**7, v))


def _mm(x: float) -> int:
    return max(-2**31, min(2**31 - 1, int(round(x * 1000.0))))
