"""Parameters of the navigation computer, readable and settable through the MAVLink parameter
protocol (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE).

Two groups, one table:
- ``NavParams``: the node's own (fusion horizon, DGPS age limit, output rate, ...), ``NAV_*``.
- every scalar field of ``nav_computer.estimators.EstimatorConfig`` (``param_table``), under a
  MAVLink id of at most 16 characters made from the field name (unit suffixes dropped, upper case,
  see ``mavlink_id``).  Tuple fields (lever arm, explicit eq. 4.9 diagonal) are not exposed.

Values travel as MAVLink ``float`` with C-cast encoding for integers (MAV_PARAM_TYPE_INT32,
ArduPilot's convention) and booleans as UINT8 0/1.  Setting a parameter validates its range and
returns the value actually applied; setting one changes the run, so a run whose parameters were
changed over MAVLink is no longer reproducible by replay (the node logs every change).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from nav_computer.estimators import EstimatorConfig

# MAV_PARAM_TYPE values (MAVLink common.xml)
MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
PARAM_ID_LEN = 16

_UNIT_TOKENS = {
    "m", "s", "mps", "mps2", "radps", "rad", "rthz", "rths", "m2", "m2ps3", "m2ps5", "per",
    "hz", "deg", "dbhz",
}


@dataclass(frozen=True)
class NavParams:
    """The node's own parameters (defaults from the scenario's ``[nav]`` table where it has
    them)."""

    horizon_delay_s: float = 0.2  # fusion horizon behind the newest IMU sample (horizon.py)
    dgps_max_age_s: float = 20.0  # corrections older than this -> standalone (10-30 s, USCG DGPS)
    output_rate_hz: float = 50.0  # nav CSV rows, GLOBAL_POSITION_INT, ATTITUDE (sim time)
    base_latency_s: float = 0.0  # base observations become usable at epoch time + this
    use_dgps: bool = True  # False forces standalone GPS (broadcast atmosphere models)
    elev_mask_deg: float = 5.0  # satellites below are not given to the estimator
    standalone_sigma_m: float = 5.0  # added (rss) to a standalone pseudorange's 1-sigma
    dgps_sigma_m: float = 0.0  # added (rss) to a DGPS-corrected pseudorange's modelled 1-sigma
    # each receiver's code noise from its datasheet: a floor under the wire's prStdev (0: the
    # wire alone); nav_computer.tuning sets it by receiver era
    rx_code_sigma_m: float = 0.0
    # MAVLink link (nav_computer.mavlink): MAV_CMD_INJECT_FAILURE is DENIED unless this is set
    # (PX4's SYS_FAILURE_EN; setting it is itself a signed PARAM_SET)
    failure_inject_enabled: bool = False
    # every good RTCM 3 frame of the reference station forwarded on MAVLink as GPS_RTCM_DATA,
    # for an autopilot that injects corrections into its own receiver (PX4, ArduPilot)
    rtcm_to_mavlink: bool = False
    # a ground station heard once and then silent this long (wall s: a GCS is a real link, even
    # in fast mode) -> "GCS link lost" (PX4's COM_DL_LOSS_T, default 10 s)
    gcs_loss_s: float = 10.0


NAV_IDS: dict[str, str] = {
    "horizon_delay_s": "NAV_HORIZON_S",
    "dgps_max_age_s": "NAV_DGPS_MAXAGE",
    "output_rate_hz": "NAV_OUT_RATE_HZ",
    "base_latency_s": "NAV_BASE_LAT_S",
    "use_dgps": "NAV_USE_DGPS",
    "elev_mask_deg": "NAV_ELEV_MASK",
    "standalone_sigma_m": "NAV_SA_SIG_M",
    "dgps_sigma_m": "NAV_DGPS_SIG_M",
    "rx_code_sigma_m": "NAV_RX_CODE_SIG",
    "failure_inject_enabled": "SYS_FAILURE_EN",
    "rtcm_to_mavlink": "NAV_RTCM_FWD",
    "gcs_loss_s": "COM_DL_LOSS_T",
}
@dataclass(frozen=True)
class ParamRange:
    """The closed interval PARAM_SET accepts for one parameter, and why its bounds are there."""

    lo: float
    hi: float
    why: str


# per NavParams field
NAV_RANGES: dict[str, ParamRange] = {
    "horizon_delay_s": ParamRange(0.0, 2.0, "fusion horizon; beyond 2 s the IMU ring buffer "
                                  "(and the output predictor) reach back further than it holds"),
    "dgps_max_age_s": ParamRange(1.0, 600.0, "below one 1 Hz correction interval every "
                                 "correction is stale; RTCM 3 corrections older than 10 min are "
                                 "meaningless (USCG DGPS: 10-30 s)"),
    "output_rate_hz": ParamRange(1.0, 400.0, "MAVLink position at least 1 Hz; above the "
                                 "fastest IMU grade's 400 Hz there is nothing new to send"),
    "base_latency_s": ParamRange(0.0, 10.0, "a negative latency would use corrections before "
                                 "they exist; 10 s is half the default DGPS age limit"),
    "use_dgps": ParamRange(0.0, 1.0, "boolean"),
    "elev_mask_deg": ParamRange(0.0, 60.0, "above 60 deg too few satellites remain for a fix"),
    "standalone_sigma_m": ParamRange(0.0, 1000.0, "an added 1-sigma, >= 0; 1 km exceeds any "
                                     "standalone error but a spoofer's"),
    "dgps_sigma_m": ParamRange(0.0, 1000.0, "an added 1-sigma, >= 0"),
    "rx_code_sigma_m": ParamRange(0.0, 100.0, "a code-noise 1-sigma, >= 0; 100 m is no GPS "
                                  "receiver"),
    "failure_inject_enabled": ParamRange(0.0, 1.0, "boolean (SYS_FAILURE_EN)"),
    "rtcm_to_mavlink": ParamRange(0.0, 1.0, "boolean"),
    "gcs_loss_s": ParamRange(1.0, 300.0, "below 1 s a GCS's 1 Hz HEARTBEAT is lost between two; "
                             "above 5 min a lost link goes unnoticed"),
}

# per EstimatorConfig scalar field.  Sigmas, noise densities and windows that a computation
# divides by, takes the inverse of, or turns into an information matrix have a positive lower
# bound (0 would divide by zero or make a covariance singular); upper bounds lie far beyond any
# sensor the bench models, so they only refuse typing errors.
EST_RANGES: dict[str, ParamRange] = {
    "gate_sigma": ParamRange(0.01, 100.0, "test ratio nu^2 / (gate^2 S): 0 divides by zero; "
                             "100 sigma is no gate at all"),
    "use_accelerometers": ParamRange(0.0, 1.0, "boolean"),
    "use_carrier_smoothing": ParamRange(0.0, 1.0, "boolean"),
    "rtk_ratio_threshold": ParamRange(1.0, 100.0, "second-best over best squared norm: below "
                                      "1 every candidate passes"),
    "rtk_min_success_rate": ParamRange(0.5, 1.0, "a probability; below 0.5 a fix is a guess"),
    "rtk_min_fixed": ParamRange(1.0, 30.0, "double differences fixed at least (1 .. the "
                                "channels a receiver tracks)"),
    "rtk_fix_and_hold": ParamRange(0.0, 1.0, "boolean"),
    "rtk_code_corr_time_s": ParamRange(0.0, 3600.0, "0 = the code's errors white; an hour "
                                       "exceeds any multipath correlation"),
    "hatch_window": ParamRange(1.0, 10000.0, "Hatch filter length M (epochs) divides the "
                               "update: 0 divides by zero; 1 = raw pseudoranges"),
    "pr_sigma_floor_m": ParamRange(0.01, 100.0, "a pseudorange 1-sigma floor: 0 gives an "
                                   "infinite weight"),
    "min_sats": ParamRange(4.0, 32.0, "a fix solves position + clock (4 unknowns); 32 GPS PRNs"),
    "clock_s1_s": ParamRange(0.0, 1e-12, "clock process-noise density (seed eq. 2.30: 4e-19); "
                             "1e-12 is a clock worse than any crystal"),
    "clock_s2_per_s": ParamRange(0.0, 1e-12, "clock-drift process-noise density (seed eq. "
                                 "2.30: 1.58e-18)"),
    "coast_after_s": ParamRange(0.1, 60.0, "at least one 10 Hz epoch interval; 60 s of "
                                "unaided INS is no longer 'coasting'"),
    "raim_enabled": ParamRange(0.0, 1.0, "boolean"),
    "raim_min_sats": ParamRange(5.0, 32.0, "residual detection needs n >= 5 (exclusion 6)"),
    "raim_p_false_alarm": ParamRange(1e-12, 0.5, "a probability in (0, 1): 0 makes the "
                                     "chi-square threshold infinite"),
    "exclusion_hold_s": ParamRange(0.0, 3600.0, "hold time >= 0; an hour is a whole pass"),
    "consistency_window": ParamRange(1.0, 1000.0, "epochs averaged: at least one"),
    "consistency_p_false_alarm": ParamRange(1e-12, 0.5, "a probability in (0, 1): 0 makes the "
                                            "chi-square threshold infinite"),
    "raim_max_exclusions": ParamRange(0.0, 8.0, "0 = detection only; more than 8 of ~12 in "
                                      "view leaves nothing to check against"),
    "clock_jump_min_m": ParamRange(0.0, 1e5, "below a 1 ms clock jump (300 km) so that one is "
                                   "still detected"),
    "gnss_reset_after_s": ParamRange(0.1, 600.0, "at least one 10 Hz epoch interval"),
    "trend_window": ParamRange(2.0, 100.0, "a trend needs two epochs (one is the one-epoch "
                               "test)"),
    "trend_p_false_alarm": ParamRange(1e-12, 0.5, "a probability in (0, 1): 0 makes the "
                                      "chi-square threshold infinite"),
    "flag_hold_s": ParamRange(0.0, 60.0, "hold time >= 0"),
    "use_doppler": ParamRange(0.0, 1.0, "boolean"),
    "doppler_sigma_mps": ParamRange(1e-3, 10.0, "a range-rate 1-sigma: 0 gives an infinite "
                                    "weight"),
    "ins_error_hold_s": ParamRange(0.0, 600.0, "hold time >= 0"),
    "accel_noise_mps2_rthz": ParamRange(1e-7, 1.0, "velocity random walk: 0 makes the process "
                                        "noise singular"),
    "gyro_noise_radps_rthz": ParamRange(1e-9, 0.1, "angle random walk: 0 makes the process "
                                        "noise singular"),
    "accel_bias_sigma_mps2": ParamRange(1e-7, 10.0, "initial 1-sigma: 0 freezes the bias state"),
    "gyro_bias_sigma_radps": ParamRange(1e-10, 0.1, "initial 1-sigma: 0 freezes the bias state"),
    "accel_bias_rw_mps2_rths": ParamRange(0.0, 0.1, "bias random walk >= 0 (0: a constant "
                                          "bias)"),
    "gyro_bias_rw_radps_rths": ParamRange(0.0, 0.01, "bias random walk >= 0 (0: a constant "
                                          "bias)"),
    "ekf_cov_period_s": ParamRange(0.001, 0.1, "covariance step: at least one 1 kHz sample; "
                                   "above 0.1 s the mean specific force smears manoeuvres"),
    "init_pos_sigma_m": ParamRange(0.01, 1e5, "initial 1-sigma > 0 (a covariance)"),
    "init_vel_sigma_mps": ParamRange(0.01, 1000.0, "initial 1-sigma > 0 (a covariance)"),
    "init_tilt_sigma_rad": ParamRange(1e-4, 3.2, "initial 1-sigma > 0, at most pi"),
    "init_yaw_sigma_rad": ParamRange(1e-4, 3.2, "initial 1-sigma > 0, at most pi"),
    "init_clock_sigma_m": ParamRange(0.01, 1e6, "initial 1-sigma > 0 (a 1 ms clock is 300 km)"),
    "init_clock_drift_sigma_mps": ParamRange(1e-3, 1e4, "initial 1-sigma > 0 (a covariance)"),
    "comp_rw_accel_bias": ParamRange(1e-6, 1e3, "eq. 4.7 weight: 0 makes the design's Riccati "
                                     "equation singular"),
    "comp_max_sats": ParamRange(4.0, 12.0, "position + clock need 4; the design is sized for "
                                "the seed's 6"),
    "comp_rv_default": ParamRange(1e-3, 1e3, "eq. 4.9 entry: 0 gives an infinite gain"),
    "comp_redesign_angle_rad": ParamRange(1e-3, 1.0, "re-linearisation angle > 0 (0 redesigns "
                                          "every epoch)"),
    "comp_accel_error_psd_m2ps3": ParamRange(1e-8, 10.0, "reported covariance PSD > 0"),
    "comp_accel_bias_rw_m2ps5": ParamRange(0.0, 1.0, "reported covariance PSD >= 0"),
    "comp_zoh_max_radius": ParamRange(0.0, 0.999, "spectral radius of the sampled loop: 1 or "
                                      "more accepts an unstable design"),
    "ins_crossover_radps": ParamRange(1e-3, 10.0, "inclinometer / gyro crossover > 0 (0: "
                                      "inclinometers never used)"),
}


def mavlink_id(field_name: str, taken: set[str]) -> str:
    """A MAVLink param id (<= 16 chars) for an EstimatorConfig field: unit tokens dropped,
    upper case, truncated; a numeric suffix resolves a collision."""
    words = [w for w in field_name.split("_") if w and w not in _UNIT_TOKENS] or [field_name]
    base = "_".join(words).upper()[:PARAM_ID_LEN].rstrip("_")
    pid, k = base, 1
    while pid in taken:
        suffix = str(k)
        pid = base[: PARAM_ID_LEN - len(suffix)] + suffix
        k += 1
    return pid


@dataclass(frozen=True)
class ParamSpec:
    param_id: str
    owner: str  # "nav" | "est"
    field: str
    kind: type  # float | int | bool
    range: ParamRange

    @property
    def mav_type(self) -> int:
        if self.kind is bool:
            return MAV_PARAM_TYPE_UINT8
        if self.kind is int:
            return MAV_PARAM_TYPE_INT32
        return MAV_PARAM_TYPE_REAL32


def _scalar_kind(v: Any) -> type | None:
    if isinstance(v, bool):
        return bool
    if isinstance(v, int):
        return int
    if isinstance(v, float):
        return float
    return None


class ParamStore:
    """The current parameter values; ``set`` validates and returns the applied value."""

    def __init__(self, nav: NavParams, est: EstimatorConfig):
        self.nav = nav
        self.est = est
        specs: list[ParamSpec] = []
        taken: set[str] = set()
        for f in fields(NavParams):
            pid = NAV_IDS[f.name]
            taken.add(pid)
            nav_kind = _scalar_kind(getattr(nav, f.name)) or float
            specs.append(ParamSpec(pid, "nav", f.name, nav_kind, _range_of(NAV_RANGES, f.name)))
        for f in fields(EstimatorConfig):
            kind = _scalar_kind(getattr(est, f.name))
            if kind is None:
                continue  # tuples / None / text: not a MAVLink scalar
            pid = mavlink_id(f.name, taken)
            taken.add(pid)
            specs.append(ParamSpec(pid, "est", f.name, kind, _range_of(EST_RANGES, f.name)))
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self._by_id = {s.param_id: s for s in specs}
        self.changes: list[tuple[str, float]] = []
        self.reverted: list[tuple[str, float, str]] = []  # (id, value not kept, why)
        self._before: tuple[str, NavParams, EstimatorConfig] | None = None

    def __len__(self) -> int:
        return len(self.specs)

    def ids(self) -> list[str]:
        return [s.param_id for s in self.specs]

    def spec(self, param_id: str) -> ParamSpec:
        try:
            return self._by_id[param_id]
        except KeyError:
            raise KeyError(f"unknown parameter {param_id!r}") from None

    def index(self, param_id: str) -> int:
        return self.specs.index(self.spec(param_id))

    def get(self, param_id: str) -> float:
        s = self.spec(param_id)
        v = getattr(self.nav if s.owner == "nav" else self.est, s.field)
        return float(v)

    def set(self, param_id: str, value: float) -> float:
        """Validate and apply; returns the value now in force.  Raises ValueError, saying why,
        if refused (the value in force is then unchanged): not finite, not an integer for an
        integer parameter, not 0/1 for a boolean, outside the parameter's range."""
        s = self.spec(param_id)
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{param_id}={value!r} is not finite")
        r = s.range
        if not r.lo <= value <= r.hi:
            raise ValueError(f"{param_id}={value:g} not in [{r.lo:g}, {r.hi:g}]: {r.why}")
        new: Any
        if s.kind is bool:
            if value not in (0.0, 1.0):
                raise ValueError(f"{param_id}={value:g} must be 0 or 1")
            new = value == 1.0
        elif s.kind is int:
            if value != round(value):
                raise ValueError(f"{param_id}={value:g} must be an integer")
            new = int(round(value))
        else:
            new = value
        self._before = (param_id, self.nav, self.est)
        if s.owner == "nav":
            self.nav = replace(self.nav, **{s.field: new})
        else:
            self.est = replace(self.est, **{s.field: new})
        self.changes.append((param_id, float(new)))
        return float(new)

    def revert(self, param_id: str, why: str) -> float:
        """Undo the last ``set`` of ``param_id`` (its value could not be applied: ``why``);
        returns the value in force again.  Raises KeyError if that was not the last change."""
        if self._before is None or self._before[0] != param_id:
            raise KeyError(f"{param_id} was not the last parameter set; nothing to revert")
        _, nav, est = self._before
        self.reverted.append((param_id, self.get(param_id), why))
        self.nav, self.est = nav, est
        self._before = None
        if self.changes and self.changes[-1][0] == param_id:
            self.changes.pop()
        return self.get(param_id)


def _range_of(table: dict[str, ParamRange], field_name: str) -> ParamRange:
    """Every parameter has a range: a field added without one is a programming error."""
    try:
        return table[field_name]
    except KeyError:
        raise KeyError(f"parameter field {field_name!r} has no range in nav_computer/params.py"
                       ) from None
