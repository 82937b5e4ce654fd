"""The installed IMU's datasheet: the figures a vendor publishes and an integrator tunes the
navigation filter from (never the emulator's random draws).  One table, shared by the IMU
emulator (``emulators.imu_can.grades`` builds its error model on these figures) and by the nav
computer (``nav_computer.tuning.default_params``: the EKF's process noise is never tighter than the
datasheet of the IMU on the wire).

Units SI: rad/s, m/s^2; densities per sqrt(Hz) (IEEE Std 952-1997 Annex C).  Sources by grade
(also in ``emulators/imu_can/grades.py``): thesis-1994 -- the seed's error types (II.G) with
magnitudes typical of early-1990s quartz rate sensors and servo accelerometers; consumer-mems --
Xsens MTi-1 datasheet; industrial -- Analog Devices ADIS16470 datasheet; tactical -- Honeywell
HG1700 brochure; navigation -- Honeywell HG9900 brochure; turn-on biases and misalignments not
on a datasheet: Groves (2013) sec. 4.4 typical values by grade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0
DEG_PER_RT_H = DEG / 60.0
MPS_PER_RT_H = 1.0 / 60.0
G0 = 9.80665
UG = G0 * 1e-6
FT_M = 0.3048


@dataclass(frozen=True)
class ImuDatasheet:
    grade: str
    gyro_noise_radps_rthz: float  # angle random walk
    gyro_bias_instability_radps: float
    gyro_turn_on_bias_radps: float  # run-to-run (or the seed's bias step)
    accel_noise_mps2_rthz: float  # velocity random walk
    accel_bias_instability_mps2: float
    accel_turn_on_bias_mps2: float
    misalignment_rad: float  # cross-axis terms, 1 sigma
    gyro_threshold_radps: float = 0.0  # smallest rate sensed (seed II.G.3 noise-floor dead band)
    accel_threshold_mps2: float = 0.0


DATASHEETS: dict[str, ImuDatasheet] = {d.grade: d for d in (
    ImuDatasheet("thesis-1994", 0.015 * DEG, 0.001 * DEG, 0.002 * DEG,
                 150 * UG, 100 * UG, 0.01, 0.005, 0.0005, 0.005),
    ImuDatasheet("consumer-mems", 0.007 * DEG, 10 * DEG_PER_H, 0.1 * DEG,
                 120 * UG, 30 * UG, 5e-3 * G0, 0.005),
    ImuDatasheet("industrial", 0.34 * DEG_PER_RT_H, 8 * DEG_PER_H, 0.05 * DEG,
                 0.037 * MPS_PER_RT_H, 13 * UG, 2e-3 * G0, 0.0017),
    ImuDatasheet("tactical", 0.125 * DEG_PER_RT_H, 1.0 * DEG_PER_H, 1.0 * DEG_PER_H,
                 0.065 * FT_M * MPS_PER_RT_H, 50 * UG, 1e-3 * G0, 0.5e-3),
    ImuDatasheet("navigation", 0.002 * DEG_PER_RT_H, 0.0035 * DEG_PER_H, 0.0035 * DEG_PER_H,
                 10 * UG, 25 * UG, 25 * UG, 0.05e-3),
)}


def datasheet(grade: str) -> ImuDatasheet:
    try:
        return DATASHEETS[grade]
    except KeyError:
        raise ValueError(
            f"IMU grade {grade!r} has no datasheet; grades: {', '.join(DATASHEETS)}") from None
