"""The telemetry encoders of ``MavlinkOut`` (``nav_computer.mavlink_out``): one method per message,
from the node's output (``PredictedOutput``), health (``NavStatus``) and GNSS fix (``GpsRaw``),
in MAVLink's units (degE7, mm, cm/s, NED).  Heights: MSL by ``gcs.Heights`` (EGM96)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav2

from archytas.frames import geodetic_to_ecef
from nav_computer.horizon import PredictedOutput
from nav_computer.mavlink import gcs
from nav_computer.mavlink.fastpack import ned_covariance_upper
from nav_computer.mavlink.types import GpsRaw, NavStatus, estimator_flags
from nav_computer.output import TangentPlane, ecef_to_geodetic_scalar

GPS_UNIX_OFFSET_S = 315_964_800  # 1980-01-06T00:00:00Z in Unix seconds
UINT32_MAX = 2**32 - 1
SENSORS = (
    mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav2.MAV_SYS_STATUS_SENSOR_GPS
    | mav2.MAV_SYS_STATUS_AHRS
    | mav2.MAV_SYS_STATUS_SENSOR_3D_MAG  # the IMU's heading reference
)


def enu_to_ned(v_enu) -> tuple[float, float, float]:
    """``archytas.frames.enu_to_ned`` for one 3-vector, as floats (north, east, down); the
    equality is tested (tests/nav_process/test_gcs_link.py)."""
    e, n, u = (float(x) for x in v_enu)
    return (n, e, -u)



def _clamp_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return hi
    return max(lo, min(hi, int(round(x))))


class TelemetryMessages:
    """Mixed into ``MavlinkOut``, which provides the attributes below."""

    mav: Any
    plane: TangentPlane
    heights: gcs.Heights
    home: gcs.Home | None
    start_gps_s: float
    leap_s: int
    _geo_of: tuple
    _warned_heights: bool
    _last_gps: tuple[float, GpsRaw] | None

    _send: Callable[[Any], None]
    _send_fast: Callable[..., None]
    _produce: Callable[..., bool]

    def _geodetic(self, out: PredictedOutput) -> tuple[float, float, float, float]:
        """(lat_deg, lon_deg, h_ellipsoid_m, h_msl_m) of the output (cached per output)."""
        if self._geo_of[0] is out:
            return self._geo_of[1]
        lat, lon, alt = ecef_to_geodetic_scalar(*self.plane.pos_ecef(out.pos_enu_m).tolist())
        lat_d, lon_d = math.degrees(float(lat)), math.degrees(float(lon))
        msl = self.heights.msl_m(float(alt), lat_d, lon_d)
        if self.heights.grid is None and not self._warned_heights:
            self._warned_heights = True
            self.statustext(mav2.MAV_SEVERITY_WARNING, "no geoid grid: MSL = ellipsoid height")
        g = (lat_d, lon_d, float(alt), msl)
        self._geo_of = (out, g)
        return g

    def _vibration(self, sim_t_s: float, st: NavStatus) -> None:
        va = st.vibration_accel_mps2
        self._send(self.mav.vibration_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), float(va[0]), float(va[1]), float(va[2]),
            _clamp_int(st.accel_clipping, 0, UINT32_MAX), 0, 0))
        self._send(self.mav.named_value_float_encode(
            _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX), b"GYRO_VIBE",
            float(max(st.vibration_gyro_radps))))

    def _system_time(self, sim_t_s: float, ms: int) -> None:
        unix_s = self.start_gps_s + sim_t_s - self.leap_s + GPS_UNIX_OFFSET_S
        self._send(self.mav.system_time_encode(_clamp_int(unix_s * 1e6, 0, 2**64 - 1), ms))

    def _heartbeat(self, st: NavStatus) -> None:
        if st.mode == "init":
            state = mav2.MAV_STATE_BOOT
        elif st.mode == "coasting" or st.imu_lost or not (st.imu_healthy and st.ahrs_healthy):
            state = mav2.MAV_STATE_CRITICAL
        else:
            state = mav2.MAV_STATE_ACTIVE
        self._send(self.mav.heartbeat_encode(
            gcs.VEHICLE_TYPE, gcs.AUTOPILOT, mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            gcs.custom_mode(st.mode), state))

    def _sys_status(self, st: NavStatus) -> None:
        health = 0
        imu_ok = st.imu_healthy and not st.imu_lost
        if imu_ok and (st.gyro_healthy is None or st.gyro_healthy):
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
        if imu_ok and (st.accel_healthy is None or st.accel_healthy):
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        if st.gps_healthy and not st.gnss_lost:
            health |= mav2.MAV_SYS_STATUS_SENSOR_GPS
        if st.ahrs_healthy and imu_ok and st.gyro_healthy is not False:
            health |= mav2.MAV_SYS_STATUS_AHRS
        if st.mag_healthy is None or st.mag_healthy:
            health |= mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
        self._send(self.mav.sys_status_encode(
            SENSORS, SENSORS, health, 0, 65535, -1, -1,
            _clamp_int(st.drop_rate * 10000.0, 0, 10000), _clamp_int(st.comm_errors, 0, 65535),
            0, 0, 0, 0))

    def _global_position(self, ms: int, out: PredictedOutput) -> None:
        lat, lon, _, msl = self._geodetic(out)
        v_ned = enu_to_ned(out.vel_enu_mps)  # the one ENU -> NED conversion (velocity)
        rel = out.pos_enu_m[2]
        self._send_fast(
            "GLOBAL_POSITION_INT",
            ms, _clamp_int(lat * 1e7, -900000000, 900000000),
            _clamp_int(lon * 1e7, -1800000000, 1800000000),
            _clamp_int(msl * 1000.0, -2**31, 2**31 - 1),
            _clamp_int(rel * 1000.0, -2**31, 2**31 - 1),
            _clamp_int(v_ned[0] * 100.0, -32768, 32767),
            _clamp_int(v_ned[1] * 100.0, -32768, 32767),
            _clamp_int(v_ned[2] * 100.0, -32768, 32767),
            _clamp_int(math.degrees(out.yaw_rad) % 360.0 * 100.0, 0, 35999))

    def _attitude(self, ms: int, out: PredictedOutput) -> None:
        g = out.gyro_body_radps
        yaw = out.yaw_rad if out.yaw_rad <= math.pi else out.yaw_rad - 2.0 * math.pi
        self._send_fast("ATTITUDE", ms, float(out.roll_rad), float(out.pitch_rad), float(yaw),
                        float(g[0]), float(g[1]), float(g[2]))

    def _local_position(self, ms: int, out: PredictedOutput) -> None:
        p = enu_to_ned(out.pos_enu_m)
        v = enu_to_ned(out.vel_enu_mps)
        self._send(self.mav.local_position_ned_encode(ms, *p, *v))

    def _local_position_cov(self, sim_t_s: float, out: PredictedOutput) -> None:
        p = enu_to_ned(out.pos_enu_m)
        v = enu_to_ned(out.vel_enu_mps)
        self._send(self.mav.local_position_ned_cov_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), mav2.MAV_ESTIMATOR_TYPE_GPS_INS,
            *p, *v, 0.0, 0.0, 0.0,
            ned_covariance_upper(out.horizon)))

    def _vfr_hud(self, out: PredictedOutput) -> None:
        _, _, _, msl = self._geodetic(out)
        ve, vn, vu = (float(x) for x in out.vel_enu_mps)
        self._send(gcs.vfr_hud(self.mav, math.hypot(ve, vn), math.degrees(out.yaw_rad) % 360.0,
                              msl, vu))

    def _altitude(self, sim_t_s: float, out: PredictedOutput) -> None:
        _, _, _, msl = self._geodetic(out)
        self._send(gcs.altitude(self.mav, _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), msl,
                               float(out.pos_enu_m[2]), self.home))

    def _estimator_status(self, sim_t_s: float, out: PredictedOutput, st: NavStatus) -> None:
        cov = np.asarray(out.horizon.pos_cov_enu_m2, float)
        h_acc = math.sqrt(max(0.0, cov[0, 0] + cov[1, 1]))
        v_acc = math.sqrt(max(0.0, cov[2, 2]))
        flags = estimator_flags(st)
        r = float(st.pr_test_ratio_max)
        self._send(self.mav.estimator_status_encode(
            _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1), flags, 0.0, r, r, 0.0, 0.0, 0.0, h_acc, v_acc))
        if not (math.isnan(st.hpl_m) and math.isnan(st.vpl_m)):
            # no standard MAVLink field carries a protection level (ESTIMATOR_STATUS's
            # pos_*_accuracy are 1-sigma): NAMED_VALUE_FLOAT, inf = not available
            ms = _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX)
            self._send(self.mav.named_value_float_encode(ms, b"HPL", float(st.hpl_m)))
            self._send(self.mav.named_value_float_encode(ms, b"VPL", float(st.vpl_m)))

    def gps_raw(self, sim_t_s: float, g: GpsRaw) -> None:
        """GPS_RAW_INT, GPS2_RAW and the NAMED_VALUE_INTs, called at every GNSS epoch; the first
        epoch with a fix sets home (HOME_POSITION sent at once)."""
        self._last_gps = (sim_t_s, g)
        if self.home is None and g.fix_type >= mav2.GPS_FIX_TYPE_3D_FIX:
            ecef = geodetic_to_ecef(math.radians(g.lat_deg), math.radians(g.lon_deg),
                                    g.alt_ellipsoid_m)
            ned = enu_to_ned(self.plane.pos_enu(np.asarray(ecef, float)))
            self.home = gcs.Home(g.lat_deg, g.lon_deg, g.alt_msl_m, ned, sim_t_s)
            self._produce("HOME_POSITION", sim_t_s, 0, None, None)
        self._gps_messages(sim_t_s, g)

    def _gps_messages(self, sim_t_s: float, g: GpsRaw, only: str | None = None) -> None:
        t_us = _clamp_int(sim_t_s * 1e6, 0, 2**63 - 1)
        lat = _clamp_int(g.lat_deg * 1e7, -900000000, 900000000)
        lon = _clamp_int(g.lon_deg * 1e7, -1800000000, 1800000000)
        alt = _clamp_int(g.alt_msl_m * 1000.0, -2**31, 2**31 - 1)
        eph = _clamp_int(g.hdop * 100.0, 0, 65535)  # UINT16_MAX: unknown (no fix)
        epv = _clamp_int(g.vdop * 100.0, 0, 65535)
        vel = _clamp_int(g.ground_speed_mps * 100.0, 0, 65534)
        cog = _clamp_int((g.cog_deg % 360.0) * 100.0, 0, 35999)
        sats = _clamp_int(g.satellites, 0, 254)
        alt_e = _clamp_int(g.alt_ellipsoid_m * 1000.0, -2**31, 2**31 - 1)
        h_acc = _clamp_int(g.h_acc_m * 1000.0, 0, UINT32_MAX)
        v_acc = _clamp_int(g.v_acc_m * 1000.0, 0, UINT32_MAX)
        vel_acc = _clamp_int(g.vel_acc_mps * 1000.0, 0, UINT32_MAX)
        if only in (None, "GPS_RAW_INT"):
            self._send(self.mav.gps_raw_int_encode(t_us, g.fix_type, lat, lon, alt, eph, epv, vel,
                                                  cog, sats, alt_e, h_acc, v_acc, vel_acc, 0, 0))
        if only in (None, "GPS2_RAW"):
            age_ms = UINT32_MAX if g.dgps_age_s is None else _clamp_int(
                max(0.0, g.dgps_age_s) * 1000.0, 0, UINT32_MAX)
            self._send(self.mav.gps2_raw_encode(t_us, g.fix_type, lat, lon, alt, eph, epv, vel,
                                               cog, sats, _clamp_int(g.dgps_numch, 0, 255),
                                               age_ms, 0, alt_e, h_acc, v_acc, vel_acc, 0))
        if only is None:
            ms = _clamp_int(sim_t_s * 1000.0, 0, UINT32_MAX)
            self._send(self.mav.named_value_int_encode(ms, b"SATS_USED", int(g.sats_used)))
            self._send(self.mav.named_value_int_encode(ms, b"SATS_EXCL", int(g.sats_excluded)))

    def statustext(self, severity: int, text: str) -> None:
        self._send(self.mav.statustext_encode(severity, text[:50].encode()))
