"""Signal faults inside a GNSS receiver : the bridge between a node's
``FaultBoard`` and ``Receiver.epoch``.

``Receiver.attach_faults(board, rng)`` installs a ``ReceiverFaults``; the receiver then asks it,
once per epoch, for an ``EpochFaults`` snapshot (``begin``) and applies it in its measurement
model.  Everything here calls the hooks of ``archytas.faults.gnss_effects`` (docs/faults.md
section 3) with the epoch's simulation time ``t_s = board.sim_s(t_gps_s)``, so a fault is applied
at sim time in fast mode (deterministic) and the scenario timeline and runtime commands act alike.

Which receiver sees what is the board's business: the rover's board applies ``gps_receiver`` and
``constellation`` faults, the station's ``reference_station``, ``constellation`` and ``dgps_link``
(contracts.faults.NODE_TARGETS).  A ``constellation`` fault is a property of the space segment and
reaches both receivers with the same value (no random draw); a fault on one receiver's target
reaches that receiver only.

Random draws (multipath burst only) come from the fault generator given to ``attach_faults``
(``archytas.faults.rng_for(scenario, node, "gnss_faults")``), never from the receiver's own
error-model streams, and none is made while no fault needs one: a fault-free run is bit-identical
to a run without a board, and a fault that draws nothing (clock step, iono scale, SA toggle, ...)
leaves every other number of the epoch bit-identical to the fault-free twin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from archytas.faults import gnss_effects as G
from archytas.faults.board import FaultBoard
from archytas.frames import ecef_to_enu_matrix, euler_to_dcm_body_to_ned, geodetic_to_ecef

# the device target of each receiver role (contracts.faults.TARGETS)
ROLE_TARGET = {"rover": "gps_receiver", "reference": "reference_station"}
MULTIPATH_CARRIER_FRAC = 0.01  # carrier multipath = code multipath / 100 (gnss_effects docs)


@dataclass(frozen=True)
class EpochFaults:
    """What the active faults do to one epoch (neutral values when nothing is active)."""

    t_s: float  # sim s of the epoch
    kinds: tuple[str, ...]  # kinds of the active faults, sorted (for the report / tests)
    off: bool  # device off: the receiver loses lock on every satellite
    stuck: bool
    sa_override: bool | None  # None = the profile decides
    iono_scale: float
    rx_clock_jump_s: float
    spoof_offset_enu_m: tuple[float, float, float]
    spoof_rate_enu_mps: tuple[float, float, float]
    iono_gradient_en: tuple[float, float] = (0.0, 0.0)  # m/m added to the rover's gradient field
    jam_term: float = 0.0  # sum of (J/S) / Q of the jammers at this receiver (gnss_effects)
    meacon_ecef_m: tuple[float, float, float] | None = None  # the meaconer's antenna
    meacon_delay_s: float = 0.0  # its receive-to-transmit delay
    week_error: int = 0  # weeks subtracted from the reported week (the encoder applies it)
    leap_step_s: int = 0  # seconds added to the reported GPS - UTC (the encoder applies it)

    @property
    def spoofing(self) -> bool:
        return any(self.spoof_offset_enu_m) or any(self.spoof_rate_enu_mps)


NO_FAULTS = EpochFaults(float("nan"), (), False, False, None, 1.0, 0.0, (0.0, 0.0, 0.0),
                        (0.0, 0.0, 0.0))


def body_az_el_deg(u_enu: np.ndarray, roll_rad: float, pitch_rad: float,
                   yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Line-of-sight unit vectors (ENU, shape (n, 3)) in body axes (FRD, 3-2-1 Euler angles of
    body w.r.t. NED as the truth contract): azimuth from the nose, clockwise toward the right
    wing, and elevation above the body x-y plane (the wing plane; + = above, toward -z_body)."""
    u = np.asarray(u_enu, dtype=float).reshape(-1, 3)
    u_ned = np.column_stack([u[:, 1], u[:, 0], -u[:, 2]])
    c_bn = euler_to_dcm_body_to_ned(roll_rad, pitch_rad, yaw_rad).T  # NED -> body
    ub = u_ned @ c_bn.T
    az = np.degrees(np.arctan2(ub[:, 1], ub[:, 0])) % 360.0
    el = np.degrees(np.arcsin(np.clip(-ub[:, 2], -1.0, 1.0)))
    return az, el


class ReceiverFaults:
    """The fault view of one receiver (one per ``Receiver``; call ``begin`` once per epoch)."""

    def __init__(self, board: FaultBoard, rng: np.random.Generator, role: str) -> None:
        self.board = board
        self.rng = rng
        self.role = role
        self.device = ROLE_TARGET[role]
        self.t_s = float("nan")
        self.epochs_with_faults = 0
        self.by_kind: dict[str, int] = {}  # epochs affected, per fault kind
        self.masked_total = 0
        self.multipath_draws = 0

    def sim_s(self, t_gps_s: float) -> float:
        return self.board.sim_s(t_gps_s)

    def begin(self, t_gps_s: float) -> EpochFaults:
        t = self.board.sim_s(t_gps_s)
        self.t_s = t
        active = self.board.all_active(t)
        if not active:
            return NO_FAULTS
        b = self.board
        kinds = tuple(sorted({a.kind for a in active}))
        self.epochs_with_faults += 1
        for k in kinds:
            self.by_kind[k] = self.by_kind.get(k, 0) + 1
        off = any(a.target == self.device for a in b.active("off", t))
        spoof = (0.0, 0.0, 0.0)
        spoof_rate = (0.0, 0.0, 0.0)
        grad = (0.0, 0.0)
        if self.role == "rover":  # spoofing and iono_gradient target the rover only (contracts.faults)
            spoof = G.spoofing_offset_enu_m(b, t)
            spoof_rate = G.spoofing_rate_enu_mps(b, t)
            grad = G.iono_gradient_en_m_per_m(b, t)
        jam = G.jamming_term(b, t) if b.active("jamming", t) else 0.0
        mc = G.meaconer(b, t)
        m_ecef, m_delay = None, 0.0
        if mc is not None:
            xyz = geodetic_to_ecef(math.radians(mc[0]), math.radians(mc[1]), mc[2])
            m_ecef, m_delay = (float(xyz[0]), float(xyz[1]), float(xyz[2])), mc[3]
        return EpochFaults(t, kinds, off, G.gnss_stuck(b, t), G.sa_enabled(b, t), G.iono_scale(b, t),
                           G.rx_clock_jump_s(b, t), spoof, spoof_rate, grad, jam, m_ecef, m_delay,
                           G.week_error(b, t) if self.role == "rover" else 0,
                           G.leap_step_s(b, t) if self.role == "rover" else 0)

    # ------------------------------------------------------------------ per satellite

    def sat_clock_m(self, prn: np.ndarray) -> np.ndarray:
        """Range error (m) ADDED to code and carrier of each PRN (satellite clock step/ramp)."""
        t = self.t_s
        if not (self.board.active("sat_clock_step", t) or self.board.active("sat_clock_ramp", t)):
            return np.zeros(len(prn))
        return np.array([G.sat_clock_error_m(self.board, t, int(k)) for k in prn])

    def sat_clock_rate_mps(self, prn: np.ndarray) -> np.ndarray:
        t = self.t_s
        if not self.board.active("sat_clock_ramp", t):
            return np.zeros(len(prn))
        return np.array([G.sat_clock_rate_mps(self.board, t, int(k)) for k in prn])

    def cycle_slips(self, prn: int, t_prev_s: float | None) -> list[tuple[int, bool]]:
        """Injected slips of ``prn`` since the previous epoch (sim s; ``gnss_effects``)."""
        t = self.t_s
        if not self.board.active("cycle_slip", t):
            return []
        return G.cycle_slips(self.board, t_prev_s, t, prn)

    def multipath_m(self, prn: np.ndarray) -> np.ndarray:
        """Extra code error (m) of a multipath burst, drawn from the fault generator (one normal
        per affected satellite per epoch, none when no burst is active)."""
        t = self.t_s
        n = len(prn)
        if not self.board.active("multipath_burst", t):
            return np.zeros(n)
        sig = np.array([G.multipath_extra_sigma_m(self.board, t, int(k)) for k in prn])
        out = np.zeros(n)
        hit = np.nonzero(sig > 0.0)[0]
        if len(hit):
            out[hit] = sig[hit] * self.rng.standard_normal(len(hit))
            self.multipath_draws += len(hit)
        return out

    def masked(self, prn: np.ndarray, el_rad: np.ndarray, az_rad: np.ndarray, u_enu: np.ndarray,
               attitude_rad: tuple[float, float, float] | None) -> set[int]:
        """PRNs hidden this epoch (sky_mask).  ``attitude_rad`` (roll, pitch, yaw): body-frame
        sectors follow the aircraft's heading AND bank; None = level, nose north."""
        t = self.t_s
        if not self.board.active("sky_mask", t):
            return set()
        roll, pitch, yaw = attitude_rad if attitude_rad is not None else (0.0, 0.0, 0.0)
        az_b, el_b = body_az_el_deg(u_enu, roll, pitch, yaw)
        sats = [(int(k), math.degrees(a) % 360.0, math.degrees(e)) for k, a, e in zip(prn, az_rad, el_rad, strict=False)]
        body = [(int(k), float(a), float(e)) for k, a, e in zip(prn, az_b, el_b, strict=False)]
        out = G.masked_prns(self.board, t, sats, heading_deg=math.degrees(yaw), sats_body=body)
        self.masked_total += len(out)
        return out

    def broadcast(self, eph, t_gps_s: float):
        """The ephemeris this receiver (and, for the station, its RTCM 1019) broadcasts: the
        navigation message, displaced by a bad_ephemeris fault (the true orbit is unchanged)."""
        rac = G.broadcast_ephemeris_error_rac_m(self.board, self.board.sim_s(t_gps_s), eph.prn)
        return G.perturbed_ephemeris(eph, rac), rac

    def station_offset_ecef_m(self, t_gps_s: float, lat_rad: float, lon_rad: float) -> np.ndarray:
        """wrong_station_position: the ARP error announced in RTCM 1005 (ENU -> ECEF)."""
        e, n, u = G.station_position_offset_enu_m(self.board, self.board.sim_s(t_gps_s))
        if e == 0.0 and n == 0.0 and u == 0.0:
            return np.zeros(3)
        return ecef_to_enu_matrix(lat_rad, lon_rad).T @ np.array([e, n, u])

    def report(self) -> dict:
        return {"fault_epochs": self.epochs_with_faults, "fault_epochs_by_kind": dict(self.by_kind),
                "fault_sats_masked": self.masked_total, "fault_multipath_draws": self.multipath_draws}
