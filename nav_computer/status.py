"""What the navigation computer says about itself on MAVLink: the health summary
(``NavStatus``: SYS_STATUS, ESTIMATOR_STATUS, HEARTBEAT's mode, ...) and the GNSS fix of an epoch
(``GpsRaw``: GPS_RAW_INT), assembled from the drivers, the estimator's solution, the wire
watchdog, the IMU checks and the protection levels."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from pymavlink.dialects.v20 import common as mav2

from archytas.contracts.ubx import NavPvt
from archytas.frames import ecef_to_geodetic
from nav_computer.dgps import dops
from nav_computer.drivers.can_imu import CanImuDriver
from nav_computer.drivers.rtcm import RtcmDriver
from nav_computer.drivers.ubx import UbxDriver
from nav_computer.estimators.checks.imu import ImuChecks
from nav_computer.integrity import IntegrityAlarm, ProtectionLevels
from nav_computer.mavlink.gcs import Heights
from nav_computer.mavlink.types import GpsRaw, NavStatus
from nav_computer.output import TangentPlane
from nav_computer.types import GnssEpoch, NavSolution


def nav_status(*, mode: str, sol: NavSolution | None, imu_drv: CanImuDriver, ubx_drv: UbxDriver,
               rtcm_drv: RtcmDriver, wire: dict[str, bool], checks: ImuChecks,
               sats_excluded: set[int], test_ratio_max: float, pl: ProtectionLevels | None,
               alarm: IntegrityAlarm) -> NavStatus:
    rej = sum(v for k, v in imu_drv.decoder.rejected.items() if k != "counter_jump")
    rej += sum(ubx_drv.rejected.values()) + sum(rtcm_drv.rejected.values())
    frames = imu_drv.frames_received + ubx_drv.framer.frames + rtcm_drv.framer.frames
    ahrs = sol is not None and "initialising" not in sol.flags and bool(
        np.all(np.isfinite(sol.pos_ecef_m)))
    last_imu = imu_drv.last_wire
    va, vg = checks.vibration_metrics()
    return NavStatus(
        mode=mode,
        # the IMU as a unit (built-in test); each sensor's own health below
        imu_healthy=last_imu is not None and not last_imu.bit_fail,
        gps_healthy=mode in ("dgps", "standalone") and not wire["gnss_lost"],
        ahrs_healthy=ahrs,
        comm_errors=int(rej),
        drop_rate=(rej / frames) if frames else 0.0,
        pr_test_ratio_max=test_ratio_max,
        sat_excluded=bool(sats_excluded),
        accel_healthy=None if last_imu is None else bool(
            last_imu.accel_valid and not last_imu.accel_saturated and not checks.bad("accel")),
        gyro_healthy=None if last_imu is None else bool(
            last_imu.gyro_valid and not last_imu.gyro_saturated and not checks.bad("gyro")),
        mag_healthy=None if last_imu is None else bool(checks.heading_ok),
        vibration_accel_mps2=va, vibration_gyro_radps=vg, vibration_high=checks.vibration_high,
        accel_clipping=checks.saturation_count("accel"),
        imu_lost=wire["imu_lost"],
        gnss_lost=wire["gnss_lost"],
        dgps_stale=wire["dgps_stale"],
        hpl_m=pl.hpl_m if pl is not None else math.nan,
        vpl_m=pl.vpl_m if pl is not None else math.nan,
        hpl_alarm=alarm.h_alarm,
        vpl_alarm=alarm.v_alarm,
    )


@lru_cache(maxsize=1)
def _heights() -> Heights:
    """The EGM96 grid, read once per process (``archytas.geoid``)."""
    return Heights()


def solution_is_real(sol: NavSolution) -> bool:
    """The estimator has initialised and its position is finite."""
    return "initialising" not in sol.flags and bool(np.all(np.isfinite(sol.pos_ecef_m)))


def gps_raw(epoch: GnssEpoch, sol: NavSolution, pvt: NavPvt | None, plane: TangentPlane,
            correction_age_s: float | None) -> GpsRaw:
    """The epoch's fix: the receiver's own (NAV-PVT) when there is one, else the solution's;
    the DOPs of the satellites offered, the DGPS figures of the corrector.  Before the first
    real solution: GPS_FIX_TYPE_NO_FIX with no position (lat/lon/alt 0, DOPs and accuracies
    unknown), as a receiver without a fix reports.  Heights: MSL from the receiver's hMSL, or
    the solution's ellipsoid height less the EGM96 undulation."""
    numch = len(epoch.sats) if epoch.differential else 0
    used, excluded = len(sol.sats_used), len(sol.sats_excluded)
    if not solution_is_real(sol):
        return GpsRaw(mav2.GPS_FIX_TYPE_NO_FIX, 0.0, 0.0, 0.0, 0.0, math.inf, math.inf, 0.0,
                      0.0, len(epoch.sats), 0.0, 0.0, 0.0, numch, correction_age_s, used,
                      excluded)
    hdop, vdop = dops(epoch, np.asarray(sol.pos_ecef_m, float))
    fix = mav2.GPS_FIX_TYPE_DGPS if epoch.differential else mav2.GPS_FIX_TYPE_3D_FIX
    if "rtk_fixed" in sol.flags:  # the rtk estimator's carrier-phase solution
        fix = mav2.GPS_FIX_TYPE_RTK_FIXED
    elif "rtk_float" in sol.flags:
        fix = mav2.GPS_FIX_TYPE_RTK_FLOAT
    cov = np.asarray(sol.pos_cov_enu_m2, float)
    if pvt is not None:
        return GpsRaw(fix, pvt.lat_deg, pvt.lon_deg, pvt.hmsl_m, pvt.height_m, hdop, vdop,
                      pvt.g_speed_mps, pvt.head_mot_deg, len(epoch.sats), pvt.h_acc_m,
                      pvt.v_acc_m, pvt.s_acc_mps, numch, correction_age_s, used, excluded)
    lat, lon, alt = ecef_to_geodetic(sol.pos_ecef_m)
    lat_d, lon_d = math.degrees(float(lat)), math.degrees(float(lon))
    v = plane.vec_enu(sol.vel_ecef_mps)
    return GpsRaw(fix, lat_d, lon_d, _heights().msl_m(float(alt), lat_d, lon_d),
                  float(alt), hdop, vdop, float(math.hypot(v[0], v[1])),
                  math.degrees(math.atan2(v[0], v[1])), len(epoch.sats),
                  math.sqrt(max(0.0, cov[0, 0] + cov[1, 1])), math.sqrt(max(0.0, cov[2, 2])),
                  0.0, numch, correction_age_s, used, excluded)
