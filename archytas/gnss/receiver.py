"""A GPS L1 C/A receiver as a pure library: measurements, tracking state and its own fix.

``Receiver(role, ...)`` is used by both emulators (rover: ``role="rover"``; reference station:
``role="reference"``) and by tests without any bus.  Call ``epoch(t_gps_s, pos_ecef_m,
vel_ecef_mps)`` at each measurement epoch (true GPS time, monotonic) with the true antenna state.

Measurement model (seed III.A.2, "Pseudorange Computation", plus carrier and Doppler):

    pr  = rho + c (b_r - dt_sv) + I + T + SA + eps_eph + MP + n_code
    cp  = [rho + c (b_r - dt_sv) - I + T + SA + eps_eph + MP/100 + n_phase] / lambda + N
    dop = -[rho_dot + c (b_r_dot - dt_sv_dot) + SA_dot] / lambda + n_dop

rho: geometric range to the *true* orbit (broadcast + ephemeris error) at transmit time, in the
ECEF frame of reception (Sagnac); dt_sv: the true satellite clock (broadcast polynomial with the
relativistic term and -TGD, plus a residual in the modern profile); I, T: the seed's nominal
atmospheric delays at this receiver's pierce points / elevations times (1 + common random
part) -- in the modern profile the truth differs from the broadcast / standard models as the
real atmosphere does: a slowly varying scale and per-satellite shape of the ionosphere, a
horizontal gradient of its vertical delay over the baseline (x obliquity, from the field origin
both receivers share), and a refractivity anomaly of the troposphere whose effect shrinks with
height (profiles.py is the table of these models and their sources); MP: multipath, a
Gauss-Markov process times an elevation curve (modern: DO-229 airborne at the rover, a GAD-shaped
ground curve at the station); n_code, n_phase: thermal noise (modern: DLL / PLL jitter at the
true C/N0, ``archytas.gnss.tracking``; each Measurement carries the sigma the receiver itself
estimates from its measured C/N0, for RXM-RAWX prStdev / cpStdev); b_r: the receiver clock (eq. 2.26), kept within +-0.5 ms by 1 ms jumps (u-blox style,
flagged ``clk_reset``; the carrier phase jumps by exactly 1 575 420 cycles, the pseudorange by
c * 1 ms); N: an integer ambiguity per satellite, drawn at lock and redrawn after every loss of
lock.  The measurement time tag is the receiver clock's reading, t + b_r.

Carrier tracking as a receiver reports it (modern profile; profiles.py has the parameters and
their sources).  The phase is in cycles with the pseudorange's sign (it grows with the range;
Doppler = -d(phase)/dt, positive when the satellite approaches), the ionosphere advancing it
where it delays the code, carrier multipath a fraction of the code's, PLL jitter from the true
C/N0, plus

    cp += W + (h - s) / 2

W: the phase wind-up (Wu et al. 1993, ``archytas.gnss.windup``), from the truth attitude at the
rover and a fixed antenna at the station; h in {0, 1}: the half cycle the Costas loop locked on
(drawn at lock, toggled by a half-cycle slip); s: the half cycle the receiver subtracts, 0 at
lock, set to h whenever the navigation-message preamble resolves it (``half_cyc`` = RXM-RAWX
halfCyc "half cycle valid", ``sub_half_cyc`` = subHalfCyc "half cycle subtracted from phase"),
kept through a half-cycle slip until the next preamble.  Slips (rate from C/N0): half a cycle (then the
half-cycle ambiguity is open again until the next preamble), 1 to a few whole cycles, or a loss
of lock (a new N and h); each restarts the lock time (``locktime_ms``), which is what a
post-processing engine (RTKLIB's ``decode_rxmrawx``: lock time decreasing, halfCyc clear or
subHalfCyc changed) turns into its loss-of-lock indicator.

The receiver's own fix (NAV-PVT) is an iterated least-squares solution of eq. 2.16 on the
broadcast (quantized) ephemeris, with the broadcast ionosphere model and Black's troposphere
removed (the seed's "correct Pseudoranges" block), and a Doppler velocity solution.

Faults (``attach_faults(board, rng)``, ``archytas.gnss.fault_model``; docs/faults.md):
with F the fault terms of the epoch,

    pr  = rho(x + dx_spoof) + c (b_r + dt_jump - dt_sv) + k_storm (I + F_grad) + T + SA_on
          + F_clk + F_mp + ...
    cp  = [... - k_storm (I + F_grad) + ... + F_clk + F_mp / 100] / lambda + N
    dop = -[... + F_clk_dot + (v + v_spoof) ...] / lambda

F_grad (iono_gradient, rover only) = obliquity x g . (rover - reference station);
masked satellites are dropped before tracking (they lose lock); "off" loses lock on every
satellite; "stuck" repeats the measurements and fix of its first epoch with advancing time tags;
a bad broadcast ephemeris changes what the receiver broadcasts and solves with
(``broadcast_ephemeris``), never the orbit it ranges to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from archytas.frames import (
    C_MPS,
    WGS84_A_M,
    WGS84_E2,
    ecef_to_enu_matrix,
    ecef_to_geodetic,
    geodetic_to_ecef,
)
from archytas.gnss import atmosphere as atm
from archytas.gnss.constellation import Constellation
from archytas.gnss.ephemeris import (
    L1_WAVELENGTH_M,
    EphemerisSet,
    rac_to_ecef,
    sagnac_rotate,
    sat_clock_drift_sps,
    sat_clock_s,
    sat_pos_vel,
    sat_states_for_receiver,
)
from archytas.gnss.errors import (
    ROLE_IDS,
    CommonErrors,
    CounterNormals,
    GaussMarkov,
    ReceiverClock,
    elevation_curve_sigma_m,
    multipath_sigma_m,
)
from archytas.gnss.errors import cn0_dbhz as nominal_cn0
from archytas.gnss.fault_model import MULTIPATH_CARRIER_FRAC, NO_FAULTS, ReceiverFaults
from archytas.gnss.geometry import NAN_DOP, Dop, dop, elevation_azimuth
from archytas.gnss.profiles import GnssProfile, clock_spectral_densities, get_profile
from archytas.gnss.tracking import (
    REACQUISITION_MARGIN_DB,
    dll_sigma_m,
    jammed_cn0_dbhz,
    pll_lock_threshold_dbhz,
    pll_sigma_m,
)
from archytas.gnss.windup import PhaseWindup

MS_CYCLES = 1_575_420  # carrier cycles of L1 in 1 ms


@dataclass(frozen=True)
class Measurement:
    prn: int
    pr_m: float
    cp_cycles: float
    do_hz: float
    cno_dbhz: float
    locktime_ms: int
    elevation_rad: float
    azimuth_rad: float
    half_cyc: bool = True  # RXM-RAWX trkStat halfCyc: the half-cycle ambiguity is resolved
    cp_valid: bool = True
    sub_half_cyc: bool = False  # trkStat subHalfCyc: half a cycle was subtracted from the phase
    pr_sigma_m: float = float("nan")  # the receiver's own estimate (RXM-RAWX prStdev)
    cp_sigma_cycles: float = float("nan")  # (RXM-RAWX cpStdev)


@dataclass(frozen=True)
class MeasurementTruth:
    """The parts of each pseudorange (arrays aligned with ``ReceiverEpoch.meas``), for tests and
    the evaluator -- never on a wire."""

    range_m: np.ndarray
    sat_clock_m: np.ndarray  # c * dt_sv (true)
    rx_clock_m: np.ndarray  # c * b_r
    iono_m: np.ndarray
    tropo_m: np.ndarray
    sa_m: np.ndarray
    eph_m: np.ndarray  # ephemeris error projected on the line of sight
    multipath_m: np.ndarray
    noise_m: np.ndarray
    sat_pos_ecef_m: np.ndarray  # true position, Sagnac-rotated
    fault_m: np.ndarray | None = None  # code range added by faults (satellite clock + multipath burst)


@dataclass(frozen=True)
class PvtFix:
    valid: bool
    pos_ecef_m: np.ndarray
    vel_ecef_mps: np.ndarray
    clock_bias_m: float
    clock_drift_mps: float
    dop: Dop
    n_used: int
    residuals_m: dict = field(default_factory=dict)
    lat_rad: float = float("nan")
    lon_rad: float = float("nan")
    alt_m: float = float("nan")


@dataclass(frozen=True)
class ReceiverEpoch:
    t_gps_s: float  # true GPS time of the measurement
    week: int
    rcv_tow_s: float  # receiver clock reading (RAWX rcvTow)
    clk_reset: bool
    meas: tuple[Measurement, ...]
    truth: MeasurementTruth
    fix: PvtFix
    dop: Dop
    n_in_view: int
    sa_on: bool = False  # SA applied this epoch (profile or sa_toggle fault)
    fault_kinds: tuple[str, ...] = ()  # kinds of the faults active at this epoch
    stuck: bool = False  # measurements repeated from the stuck fault's first epoch
    week_error: int = 0  # weeks the receiver's reported week is off (week_rollover fault)
    leap_step_s: int = 0  # seconds added to its GPS - UTC (leap_second fault)


@dataclass
class _Track:
    ambiguity: int
    lock_start_s: float
    half: int = 0  # the Costas loop's half cycle (0/1): the raw phase carries + half / 2
    sub: int = 0  # the half cycle the receiver subtracts (subHalfCyc), set at each resolution
    half_resolved_s: float = -math.inf  # when the preamble resolves the half cycle (halfCyc)


class Receiver:
    def __init__(self, role: str, seed: int, start_gps_s: float, profile: GnssProfile,
                 constellation: Constellation, elevation_mask_deg: float = 5.0,
                 compute_fix: bool = True,
                 field_origin_deg: tuple[float, float] | None = None):
        """``field_origin_deg`` (lat, lon): the point from which the ionospheric gradient field
        (and the rover-only ``iono_gradient`` fault) is measured; every receiver of a scenario
        must get the same one (``from_scenario`` gives the reference station's).  None: the
        whole degree nearest the first epoch's position."""
        if role not in ROLE_IDS:
            raise ValueError(f"role must be one of {', '.join(ROLE_IDS)}")
        self.role = role
        self.seed = int(seed)
        self.profile = p = profile
        self.constellation = constellation
        self.mask_rad = math.radians(elevation_mask_deg)
        self.compute_fix = compute_fix
        anchor = math.floor(start_gps_s) - 10.0  # grid anchor shared by every receiver
        self.common = CommonErrors(self.seed, anchor, p)
        rid = ROLE_IDS[role]
        self.rng = np.random.default_rng([self.seed, rid, 1])
        crng = np.random.default_rng([self.seed, rid, 2])
        s1, s2 = clock_spectral_densities(p.clock_standard) if p.clock_on else (0.0, 0.0)
        b0 = crng.uniform(-1, 1) * p.clock_init_bias_max_s if p.clock_on else 0.0
        d0 = crng.uniform(-1, 1) * p.clock_init_drift_max if p.clock_on else 0.0
        self.clock = ReceiverClock(s1, s2, np.random.default_rng([self.seed, rid, 3]), b0, d0)
        self.ms_jumps = 0
        if p.mp_model == "do229":  # airborne curve at the rover, ground curve at the station
            if role == "rover":
                self._mp_curve = (p.mp_air_a0_m, p.mp_air_a1_m, p.mp_air_el0_deg)
                mp_tau = p.mp_air_tau_s
            else:
                self._mp_curve = (p.mp_gnd_a0_m, p.mp_gnd_a1_m, p.mp_gnd_el0_deg)
                mp_tau = p.mp_gnd_tau_s
        elif p.mp_model == "exp":
            self._mp_curve = None
            mp_tau = p.mp_tau_s
        else:
            raise ValueError(f"mp_model = {p.mp_model!r}; allowed: exp, do229")
        self.mp = GaussMarkov(CounterNormals(self.seed, rid, 10), 1.0, mp_tau, anchor)
        self.field_origin_deg = field_origin_deg
        self.tracks: dict[int, _Track] = {}
        self.slips = 0
        self.slips_by_kind: dict[str, int] = {"half": 0, "cycles": 0, "loss": 0}
        self.slips_injected = 0  # the cycle_slip fault's (not in slips / slips_by_kind)
        self.jam_lock_losses = 0  # satellites lost to the jamming fault (tracking.py)
        self._jam_lost: set[int] = set()  # PRNs not tracked under it until reacquired
        self._meaconed = False  # tracking a meaconer's rebroadcast (fault_model)
        # half cycles and slip kinds: a stream of their own, so that the seed's draws are kept
        self._trk_rng = np.random.default_rng([self.seed, rid, 4])
        self.windup = PhaseWindup() if p.windup_on else None
        self.clock_resets = 0
        self._last_t: float | None = None
        self._fix_pos = None
        self._fix_clock_m = 0.0
        self._bcast_cache: dict = {}
        self.faults: ReceiverFaults | None = None
        self._stuck: ReceiverEpoch | None = None
        self._fx = NO_FAULTS

    def attach_faults(self, board, rng: np.random.Generator) -> ReceiverFaults:
        """Apply the faults of ``board`` (a ``FaultBoard``) from now on; ``rng`` draws the random
        fault effects (``archytas.faults.rng_for(scenario, node, "gnss_faults")``)."""
        self.faults = ReceiverFaults(board, rng, self.role)
        return self.faults

    def broadcast_ephemeris(self, prn: int, t_gps_s: float):
        """The navigation message of ``prn`` at t as this receiver decodes (and the station
        re-broadcasts in RTCM 1019): the constellation's broadcast ephemeris, displaced by an
        active bad_ephemeris fault."""
        eph = self.constellation.broadcast(int(prn), t_gps_s)
        if self.faults is None:
            return eph
        return self.faults.broadcast(eph, t_gps_s)[0]

    @classmethod
    def from_scenario(cls, role: str, scenario, compute_fix: bool | None = None,
                      constellation: Constellation | None = None, **profile_overrides) -> Receiver:
        g = scenario.gnss
        start = scenario.time.start_gps.seconds
        cons = constellation or Constellation(start, g.constellation)
        prof = get_profile(g.profile, **profile_overrides)
        st = scenario.reference_station
        return cls(role, scenario.seed, start, prof, cons, g.elevation_mask_deg,
                   compute_fix=(role == "rover") if compute_fix is None else compute_fix,
                   field_origin_deg=(st.lat_deg, st.lon_deg))

    def field_offset_en_m(self, lat_rad: float, lon_rad: float) -> tuple[float, float]:
        """(east, north) m of a position from the gradient field's origin: the WGS 84 radii of
        curvature at the origin (N cos(lat) dlon, M dlat; the field spans tens of km)."""
        if self.field_origin_deg is None:
            self.field_origin_deg = (round(math.degrees(lat_rad)), round(math.degrees(lon_rad)))
        lat0, lon0 = (math.radians(v) for v in self.field_origin_deg)
        w = 1.0 - WGS84_E2 * math.sin(lat0) ** 2
        n_m = WGS84_A_M / math.sqrt(w)
        m_m = WGS84_A_M * (1.0 - WGS84_E2) / w**1.5
        dlon = (lon_rad - lon0 + math.pi) % (2.0 * math.pi) - math.pi
        return n_m * math.cos(lat0) * dlon, m_m * (lat_rad - lat0)

    # ------------------------------------------------------------------ the epoch

    def _clock_update(self, t: float) -> bool:
        if self._last_t is not None:
            self.clock.step(t - self._last_t)
        self._last_t = t
        reset = False
        if self.profile.ms_clock_jumps:
            b = self.clock.bias_s - self.ms_jumps * 1e-3
            while abs(b) > 0.5e-3:
                step = 1 if b > 0 else -1
                self.ms_jumps += step
                b -= step * 1e-3
                reset = True
        if reset:
            self.clock_resets += 1
        return reset

    @property
    def clock_bias_s(self) -> float:
        """The receiver clock's offset from GPS time (after its ms jumps)."""
        return self.clock.bias_s - self.ms_jumps * 1e-3

    def _jam_tracking(self, prn: np.ndarray, el: np.ndarray, jam_term: float,
                      vis: np.ndarray) -> np.ndarray:
        """The visible satellites the jammer leaves tracked (``vis`` filtered): a satellite
        whose effective C/N0 (true, without the measurement jitter) falls below the carrier
        loop's lock threshold is lost, the weakest first as the J/S rises; it is reacquired
        once REACQUISITION_MARGIN_DB above the threshold (tracking.py), with a new ambiguity."""
        p = self.profile
        cn0 = jammed_cn0_dbhz(nominal_cn0(el, p.cn0_zenith_dbhz, p.cn0_horizon_drop_db), jam_term)
        thr = pll_lock_threshold_dbhz(p.pll_bandwidth_hz, p.predetection_s)
        keep = np.ones(len(vis), dtype=bool)
        for j, k in enumerate(int(x) for x in prn):
            if k in self._jam_lost:
                if cn0[j] >= thr + REACQUISITION_MARGIN_DB:
                    self._jam_lost.discard(k)
                else:
                    keep[j] = False
            elif cn0[j] < thr:
                self._jam_lost.add(k)
                self.jam_lock_losses += 1
                keep[j] = False
        self._jam_lost &= {int(x) for x in prn}  # set: a satellite gone below the mask
        return vis[keep]

    def epoch(self, t_gps_s: float, pos_ecef_m, vel_ecef_mps=(0.0, 0.0, 0.0),
              lat_rad: float | None = None, lon_rad: float | None = None,
              alt_m: float | None = None,
              attitude_rad: tuple[float, float, float] | None = None) -> ReceiverEpoch:
        """One epoch at true GPS time t with the true antenna state.  ``attitude_rad`` (roll,
        pitch, yaw of the body w.r.t. NED, truth contract) is used by body-frame sky masks only
        (None: level, nose north)."""
        p = self.profile
        t = float(t_gps_s)
        rx = np.asarray(pos_ecef_m, dtype=float)
        vrx = np.asarray(vel_ecef_mps, dtype=float)
        if lat_rad is None or lon_rad is None or alt_m is None:
            la, lo, al = ecef_to_geodetic(rx)
            lat_rad, lon_rad, alt_m = float(la), float(lo), float(al)
        fault_prev_s = self.faults.t_s if self.faults is not None else None  # the last epoch's
        fx = self.faults.begin(t) if self.faults is not None else NO_FAULTS
        self._fx = fx
        r_enu = ecef_to_enu_matrix(lat_rad, lon_rad)
        if fx.spoofing:  # every range from the false antenna position (and velocity); clock true
            rx = rx + r_enu.T @ np.asarray(fx.spoof_offset_enu_m)
            vrx = vrx + r_enu.T @ np.asarray(fx.spoof_rate_enu_mps)
        meacon_m = meacon_rate = 0.0  # the meaconer's extra path and its rate (gnss_effects)
        t_sat = t
        if fx.meacon_ecef_m is not None:  # every range as the meaconer's antenna received it
            pm = np.asarray(fx.meacon_ecef_m, dtype=float)
            d = rx - pm
            dist = float(np.linalg.norm(d))
            meacon_m = dist + C_MPS * fx.meacon_delay_s
            meacon_rate = float(d @ vrx) / dist if dist > 0.0 else 0.0
            t_sat = t - meacon_m / C_MPS  # it passed the meaconer that much earlier
            rx, vrx = pm, np.zeros(3)
            la, lo, al = ecef_to_geodetic(pm)
            lat_rad, lon_rad, alt_m = float(la), float(lo), float(al)
            r_enu = ecef_to_enu_matrix(lat_rad, lon_rad)
        if (fx.meacon_ecef_m is not None) != self._meaconed:
            self._meaconed = not self._meaconed
            self.tracks.clear()  # captured by (or released from) the rebroadcast: reacquired
        clk_reset = self._clock_update(t)
        b = self.clock_bias_s + fx.rx_clock_jump_s  # an unannounced jump: clkReset not set
        bdot = self.clock.drift
        es_all = self.constellation.truth_set(t)
        prn_all = es_all.prn
        rac = self.common.eph_rac_m(prn_all, t)
        st = sat_states_for_receiver(es_all, t_sat, rx, pos_offset_rac_m=rac)
        u_enu = st.los_ecef @ r_enu.T
        el, az = elevation_azimuth(u_enu)
        vis = np.nonzero(el >= self.mask_rad)[0]
        if self.faults is not None and len(vis):
            hidden = self.faults.masked(prn_all[vis], el[vis], az[vis], u_enu[vis], attitude_rad)
            if hidden:
                vis = np.array([i for i in vis if int(prn_all[i]) not in hidden], dtype=int)
        if (fx.jam_term > 0.0 or self._jam_lost) and len(vis):
            vis = self._jam_tracking(prn_all[vis], el[vis], fx.jam_term, vis)
        prn = prn_all[vis]
        el, az, u_enu = el[vis], az[vis], u_enu[vis]
        n = len(vis)
        rng_m = st.range_m[vis]
        los = st.los_ecef[vis]
        # ephemeris error along the line of sight: true range minus range to the broadcast orbit
        # (first order: the offset is metres against 20 000 km, the neglected term is < 1 um)
        eph_m = np.einsum("ij,ij->i", rac_to_ecef(st.pos_ecef_m[vis], st.vel_ecef_mps[vis],
                                                   rac[vis]), los) if p.eph_on else np.zeros(n)
        tow = t % 604_800.0
        # atmosphere: nominal model at this receiver x (1 + common random part)
        if p.iono_on:
            iono_nom = atm.iono_delay_m(p.iono_coeffs, lat_rad, lon_rad, el, az, tow,
                                        obliquity=p.iono_obliquity)
            if p.iono_shape_frac > 0:  # truth = broadcast x (1 + scale + per-satellite shape)
                k_iono = 1.0 + self.common.iono_factor(t) + self.common.iono_shape_factor(prn, t)
                iono = iono_nom * np.maximum(k_iono, p.iono_min_factor)
            else:
                iono = iono_nom * (1.0 + self.common.iono_factor(t))
            grad = self.common.iono_gradient_en(t)
            if fx.iono_gradient_en != (0.0, 0.0):  # iono_gradient fault (rover only)
                grad = (grad[0] + fx.iono_gradient_en[0], grad[1] + fx.iono_gradient_en[1])
            if grad != (0.0, 0.0):  # spatial gradient of the vertical delay x obliquity
                iono = iono + atm.iono_gradient_delay_m(el, grad, self.field_offset_en_m(lat_rad, lon_rad))
            if fx.iono_scale != 1.0:  # iono_storm (seed eq. 2.18-2.24 scaled)
                iono = iono * fx.iono_scale
        else:
            iono = np.zeros(n)
        if p.tropo_on:
            pa, tc = atm.standard_atmosphere(alt_m) if p.tropo_height_scaling else (1.0, 15.0)
            tropo = atm.tropo_delay_m(el, pa, tc) * (1.0 + self.common.tropo_factor(prn, t))
            if p.tropo_refractivity_sigma > 0:  # true atmosphere != standard (DO-253 sigma_N)
                tropo = tropo + atm.refractivity_anomaly_delay_m(
                    el, self.common.refractivity_anomaly(t), alt_m, p.tropo_scale_height_m)
        else:
            tropo = np.zeros(n)
        sa_on = p.sa_on if fx.sa_override is None else fx.sa_override
        sa = self.common.sa_m(prn, t, on=sa_on)
        sa_dot = self.common.sa_rate_mps(prn, t, on=sa_on)
        satclk_m = C_MPS * st.clock_s[vis] + self.common.satclk_m(prn, t)
        cn0_nominal = nominal_cn0(el, p.cn0_zenith_dbhz, p.cn0_horizon_drop_db)
        cn0_true = jammed_cn0_dbhz(cn0_nominal, fx.jam_term)
        cn0 = cn0_true + p.cn0_sigma_db * self.rng.standard_normal(n)  # as measured
        if p.tracking_loop:  # thermal noise at the true C/N0; the estimate at the measured one
            sig = dll_sigma_m(cn0_true, p.dll_bandwidth_hz, p.dll_spacing_chips, p.predetection_s)
            sig_est = dll_sigma_m(cn0, p.dll_bandwidth_hz, p.dll_spacing_chips, p.predetection_s)
            sig_cp = pll_sigma_m(cn0_true, p.pll_bandwidth_hz, p.predetection_s)
            sig_cp_est = pll_sigma_m(cn0, p.pll_bandwidth_hz, p.predetection_s)
        else:
            if p.code_sigma_scale_cn0:
                sig = p.code_sigma_m * np.sqrt(10.0 ** ((45.0 - cn0) / 10.0))
            else:
                sig = np.full(n, p.code_sigma_m)
            sig_est = sig
            sig_cp = sig_cp_est = p.carrier_sigma_m
            if fx.jam_term > 0.0:  # the profile's noise holds at the nominal C/N0; a jammer
                # raises it as the loops' thermal jitter grows (tracking.py formulas)
                args = (p.dll_bandwidth_hz, p.dll_spacing_chips, p.predetection_s)
                if not p.code_sigma_scale_cn0:  # (else already scaled by the measured C/N0)
                    sig = sig_est = sig * dll_sigma_m(cn0_true, *args) \
                        / dll_sigma_m(cn0_nominal, *args)
                sig_cp = sig_cp_est = p.carrier_sigma_m * (
                    pll_sigma_m(cn0_true, p.pll_bandwidth_hz, p.predetection_s)
                    / pll_sigma_m(cn0_nominal, p.pll_bandwidth_hz, p.predetection_s))
        noise = sig * self.rng.standard_normal(n)
        if p.mp_on:
            if self._mp_curve is not None:
                mp = elevation_curve_sigma_m(el, *self._mp_curve) * self.mp.value(t)[prn]
            else:
                mp = multipath_sigma_m(el, p.mp_code_m, p.mp_el0_deg) * self.mp.value(t)[prn]
        else:
            mp = np.zeros(n)
        clock_m = C_MPS * b
        common_part = rng_m + clock_m - satclk_m + tropo + sa + meacon_m
        pr = common_part + iono + mp + noise
        phase_m = common_part - iono + p.mp_carrier_frac * mp \
            + sig_cp * self.rng.standard_normal(n)
        vsat = st.vel_ecef_mps[vis]
        rho_dot = np.einsum("ij,ij->i", vsat - vrx, los)
        sat_drift = st.clock_drift_sps[vis]
        # the phase's rate: geometry, clocks, SA, and (modern) the slow processes the phase sees
        # -- the ionosphere advancing it and the satellite clock residual (-d(phase)/dt)
        slow_rate = np.zeros(n)
        if p.slow_grid_s != 1.0:
            slow_rate = -self.common.satclk_rate_mps(prn, t)
            if p.iono_on and p.iono_shape_frac > 0:
                k_ok = k_iono > p.iono_min_factor
                slow_rate = slow_rate - np.where(
                    k_ok, iono_nom * self.common.iono_factor_rate(prn, t), 0.0) * fx.iono_scale
        dop_hz = -(rho_dot + C_MPS * (bdot - sat_drift) + sa_dot + slow_rate + meacon_rate) \
            / L1_WAVELENGTH_M \
            + p.doppler_sigma_hz * self.rng.standard_normal(n)
        fault_m = None
        if self.faults is not None and n:
            # satellite clock step/ramp: code and carrier alike (+ = longer); multipath burst:
            # code, carrier / 100; drawn after the model's own draws (their streams untouched)
            f_clk = self.faults.sat_clock_m(prn)
            f_mp = self.faults.multipath_m(prn)
            if f_clk.any() or f_mp.any():
                fault_m = f_clk + f_mp
                pr = pr + fault_m
                phase_m = phase_m + f_clk + MULTIPATH_CARRIER_FRAC * f_mp
            f_rate = self.faults.sat_clock_rate_mps(prn)
            if f_rate.any():
                dop_hz = dop_hz - f_rate / L1_WAVELENGTH_M
        # tracking: ambiguities, half cycles, slips and lock times
        dt = 0.0 if self._prev_t_for_slips is None else t - self._prev_t_for_slips
        self._prev_t_for_slips = t
        wind = (self.windup.cycles(t, prn, st.pos_ecef_m[vis], rx, lat_rad, lon_rad, attitude_rad)
                if self.windup is not None else np.zeros(n))
        seen = set()
        meas = []
        cp = np.empty(n)
        lock_ms = np.empty(n, dtype=int)
        half_ok = np.ones(n, dtype=bool)
        sub_half = np.zeros(n, dtype=bool)
        for j in range(n):
            k = int(prn[j])
            seen.add(k)
            tr = self.tracks.get(k)
            slip = False
            if tr is not None and p.slip_rate_per_s > 0 and dt > 0:
                weak = cn0[j] < p.slip_weak_cn0_dbhz
                rate = p.slip_rate_per_s * (p.slip_weak_factor if weak else 1.0)
                slip = self.rng.random() < rate * dt
            kind = "loss"
            if slip:
                self.slips += 1
                kind = self._slip_kind(bool(cn0[j] < p.slip_weak_cn0_dbhz))
                self.slips_by_kind[kind] += 1
            if tr is None or kind == "loss" and slip:
                amb = int(round((pr[j] - phase_m[j]) / L1_WAVELENGTH_M)) + int(self.rng.integers(-1000, 1001))
                tr = _Track(amb, t)
                if p.half_cycle_model:
                    tr.half = int(self._trk_rng.integers(0, 2))
                    tr.half_resolved_s = self._half_resolution_s(t)
                self.tracks[k] = tr
            elif slip and kind == "half":
                h2 = 2 * tr.ambiguity + tr.half + (1 if self._trk_rng.random() < 0.5 else -1)
                tr.ambiguity, tr.half = h2 // 2, h2 % 2
                tr.lock_start_s = t
                tr.half_resolved_s = self._half_resolution_s(t)
            elif slip:  # whole cycles, lock kept
                m_cyc = int(self._trk_rng.integers(1, p.slip_small_max_cycles + 1))
                tr.ambiguity += m_cyc if self._trk_rng.random() < 0.5 else -m_cyc
                tr.lock_start_s = t
            if fx.kinds and "cycle_slip" in fx.kinds and self.faults is not None:
                prev = None if fault_prev_s is None or math.isnan(fault_prev_s) else fault_prev_s
                for halves, keep_lock in self.faults.cycle_slips(k, prev):
                    h2 = 2 * tr.ambiguity + tr.half + halves  # in half cycles
                    tr.ambiguity, tr.half = h2 // 2, h2 % 2
                    self.slips_injected += 1
                    if not keep_lock:  # noticed: as the receiver's own slips
                        tr.lock_start_s = t
                        if halves % 2:
                            tr.half_resolved_s = self._half_resolution_s(t)
            lock_ms[j] = int(round((t - tr.lock_start_s) * 1000.0))
            if p.half_cycle_model:
                half_ok[j] = t >= tr.half_resolved_s
                if half_ok[j]:
                    tr.sub = tr.half  # the preamble's polarity says which half cycle it is
                sub_half[j] = tr.sub == 1  # kept through a half-cycle slip until re-resolved
                offset = 0.5 * (tr.half - tr.sub)
            else:
                half_ok[j] = lock_ms[j] >= 500
                offset = 0.5 * tr.half  # 0 but after an injected half-cycle slip
            # a 1 ms clock jump is 1 575 420 cycles
            cp[j] = phase_m[j] / L1_WAVELENGTH_M + tr.ambiguity + offset + wind[j]
        for k in [k for k in self.tracks if k not in seen]:
            del self.tracks[k]  # loss of lock: a new ambiguity when it is reacquired
        if fx.off:
            self.tracks.clear()  # device off: lock lost on every satellite (output dropped by the link)
        pr_sig = np.broadcast_to(sig_est, (n,))
        cp_sig = np.broadcast_to(np.asarray(sig_cp_est) / L1_WAVELENGTH_M, (n,))
        for j in range(n):
            meas.append(Measurement(
                prn=int(prn[j]), pr_m=float(pr[j]), cp_cycles=float(cp[j]), do_hz=float(dop_hz[j]),
                cno_dbhz=float(cn0[j]), locktime_ms=int(lock_ms[j]), elevation_rad=float(el[j]),
                azimuth_rad=float(az[j]), half_cyc=bool(half_ok[j]),
                pr_sigma_m=float(pr_sig[j]), cp_sigma_cycles=float(cp_sig[j]),
                sub_half_cyc=bool(sub_half[j])))
        truth = MeasurementTruth(rng_m, satclk_m, np.full(n, clock_m), iono, tropo, sa, eph_m, mp,
                                 noise, st.pos_ecef_m[vis], fault_m)
        d = dop(u_enu) if n >= 4 else NAN_DOP
        fix = self._solve(t, prn, pr, dop_hz, el, az, d) if self.compute_fix else _no_fix(d, n)
        rcv_t = t + b
        week = int(rcv_t // 604_800.0)
        ep = ReceiverEpoch(t, week, rcv_t - week * 604_800.0, clk_reset, tuple(meas), truth,
                           fix, d, n, bool(sa_on), fx.kinds, week_error=fx.week_error,
                           leap_step_s=fx.leap_step_s)
        if not fx.stuck:
            self._stuck = None
            return ep
        if self._stuck is None:  # the fault's first epoch: measured normally, then repeated
            self._stuck = ep
            return replace(ep, stuck=True)
        s = self._stuck  # frozen measurements and fix, time tags advancing
        return replace(s, t_gps_s=ep.t_gps_s, week=ep.week, rcv_tow_s=ep.rcv_tow_s,
                       clk_reset=False, sa_on=ep.sa_on, fault_kinds=ep.fault_kinds, stuck=True,
                       week_error=ep.week_error, leap_step_s=ep.leap_step_s)

    _prev_t_for_slips: float | None = None

    def _slip_kind(self, weak: bool) -> str:
        """What a slip is: "half" (+-1/2 cycle), "cycles" (a few whole cycles) or "loss"."""
        p = self.profile
        f_half = p.slip_half_frac_weak if weak else p.slip_half_frac
        if f_half == 0.0 and p.slip_small_frac == 0.0:
            return "loss"  # the seed's slips: no draw (its streams untouched)
        u = self._trk_rng.random()
        if u < f_half:
            return "half"
        if u < f_half + p.slip_small_frac:
            return "cycles"
        return "loss"

    def _half_resolution_s(self, t_lock_s: float) -> float:
        """When the half-cycle ambiguity of a lock (or of a half-cycle slip) at t is resolved:
        bit synchronisation, then the next subframe start (TLM preamble) and the TLM and HOW
        words whose parity confirms it (IS-GPS-200; profiles.py)."""
        p = self.profile
        t_sync = t_lock_s + p.bit_sync_s
        return math.ceil(t_sync / p.subframe_s) * p.subframe_s + 2.0 * p.nav_word_s

    # ------------------------------------------------------------------ own fix

    def _broadcast_set(self, prn: np.ndarray, t: float) -> EphemerisSet:
        ephs = [self.broadcast_ephemeris(int(k), t) for k in prn]
        key = tuple((e.prn, e.iode, e.toe_s, e.week, e.m0_rad, e.sqrt_a_sqrtm, e.i0_rad) for e in ephs)
        es = self._bcast_cache.get(key)
        if es is None:
            if len(self._bcast_cache) > 16:
                self._bcast_cache.clear()
            es = EphemerisSet(ephs)
            self._bcast_cache[key] = es
        return es

    def _solve(self, t: float, prn, pr, dop_hz, el, az, d: Dop) -> PvtFix:
        """Iterated least squares on eq. 2.16 with broadcast ephemeris and model corrections."""
        n = len(prn)
        if n < 4:
            return _no_fix(d, n)
        p = self.profile
        es = self._broadcast_set(prn, t)
        x = self._fix_pos if self._fix_pos is not None else np.zeros(3)
        cb = self._fix_clock_m
        t_rcv = t + self.clock_bias_s + self._fx.rx_clock_jump_s  # its clock reading
        pos_sv = vel_sv = None
        corr = None
        for it in range(10 if self._fix_pos is None else 3):
            tau = pr / C_MPS - cb / C_MPS
            t_tx = t_rcv - cb / C_MPS - tau
            pos_sv, vel_sv, ek = sat_pos_vel(es, t_tx)
            clk = sat_clock_s(es, t_tx, ek=ek)
            ps = sagnac_rotate(pos_sv, tau)
            if corr is None or it < 2:
                if np.linalg.norm(x) > 6.0e6:
                    la, lo, al = ecef_to_geodetic(x)
                    corr = np.zeros(n)
                    if p.iono_on:
                        corr = corr + atm.iono_delay_m(p.iono_coeffs, float(la), float(lo), el, az,
                                                       t % 604_800.0, obliquity=p.iono_obliquity)
                    if p.tropo_on:
                        pa, tc = atm.standard_atmosphere(float(al)) if p.tropo_height_scaling else (1.0, 15.0)
                        corr = corr + atm.tropo_delay_m(el, pa, tc)
                else:
                    corr = np.zeros(n)
            dvec = ps - x
            rho = np.linalg.norm(dvec, axis=1)
            u = dvec / rho[:, None]
            y = pr + C_MPS * clk - corr - rho - cb
            g = np.hstack([-u, np.ones((n, 1))])
            dx, *_ = np.linalg.lstsq(g, y, rcond=None)
            x = x + dx[:3]
            cb += dx[3]
            if np.linalg.norm(dx[:3]) < 1e-3:
                break
        resid = y - g @ dx
        # velocity from Doppler: -lambda dop = (v_sv - v) . u + c (drift - sv_drift)
        rr = -dop_hz * L1_WAVELENGTH_M + C_MPS * sat_clock_drift_sps(es, t_rcv)
        vs = sagnac_rotate(vel_sv, pr / C_MPS)
        yv = rr - np.einsum("ij,ij->i", vs, u)
        sol, *_ = np.linalg.lstsq(np.hstack([-u, np.ones((n, 1))]), yv, rcond=None)
        self._fix_pos, self._fix_clock_m = x.copy(), float(cb)
        la, lo, al = ecef_to_geodetic(x)
        return PvtFix(True, x, sol[:3], float(cb), float(sol[3]), d, n,
                      {int(k): float(r) for k, r in zip(prn, resid, strict=False)}, float(la), float(lo), float(al))


def _no_fix(d: Dop, n: int) -> PvtFix:
    nan3 = np.full(3, np.nan)
    return PvtFix(False, nan3, nan3, float("nan"), float("nan"), d, n)


def station_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    return geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
