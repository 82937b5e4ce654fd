"""GNSS error profiles (``scenario.gnss.profile``).  Every error source is switchable.

This table is the single home of the error models' parameters and their sources
(docs/error_budget.md is the one-page reading of the modern column over a DGPS baseline).

| parameter | thesis-1994 (seed) | modern | source |
| --- | --- | --- | --- |
| ionosphere, truth | half-cosine, A 20 ns, P 12 h, DC 5 ns, T_p 14:00; x (1 + 12.5 % white) | broadcast model x (1 + s(t) + d_prn(t)): common scale s 45 % (GM 1 h) and per-satellite shape d 20 % (GM 1 h), factor floored at 0.1; RMS difference from the broadcast model ~49 % | seed II.D.1.a, III.A.2 (gain 0.125); Klobuchar (1987) IEEE TAES 23(3): the broadcast model removes ~50 % RMS of the delay |
| ionosphere, broadcast (AID-HUI, nav computer) | the same half-cosine | the same half-cosine (unchanged on the wire) | seed eq. 2.18-2.24 |
| ionospheric spatial gradient | none | vertical-delay gradient (east, north) 4 mm/km sigma per axis, GM 30 min, x obliquity (eq. 2.23) at each receiver's position, from a field origin shared by both receivers (the reference station) | RTCA DO-253 / GBAS nominal sigma_vig = 4 mm/km; tau: travelling-disturbance periods of tens of minutes (engineering choice) |
| troposphere, model | Black, P 1 atm, T 15 C | Black at the receiver's standard-atmosphere P, T | II.D.1.b, eq. 2.25 |
| troposphere, truth | the model x (1 + 7.5 % white, per satellite) | the model x (1 + 2 % per satellite, GM 1 h) + refractivity anomaly dN (sigma 10 N-units, GM 1 h): dN 1e-6 h0 exp(-h/h0) / sqrt(0.002 + sin^2 el), h0 7600 m, so the station-to-aircraft residual is dN 1e-6 h0 (1 - exp(-dh/h0)) m(el) | seed eq. 2.25; RTCA DO-253 tropospheric residual (sigma_N 10, h0 7600 m); the zenith error common to all satellites is the anomaly's (7.6 cm at the ground), the per-satellite 2 % is azimuthal asymmetry and mapping error (horizontal gradients ~1 mm zenith-equivalent, ~3 cm at 10 deg: Bar-Sever, Kroger & Borjesson 1998, JGR 103(B3); engineering choice of 2 %, above that) -- the seed's 7.5 % per satellite scaled each receiver's whole delay, so 7.5 % of the 355 m height difference's delay (4-9 cm at 10 deg) differed from satellite to satellite, which no real atmosphere does and which made L1 integer fixes fail |
| SA | 5 m sigma, Gauss-Markov tau 180 s, per satellite | off (switched off 2 May 2000) | II.D.2, III.A.4 |
| ephemeris | 0.5 m radial, 3.5 m along/cross (2-sigma), white | 0.1 m radial, 0.6 m along/cross (2-sigma), GM 2 h | II.D.4 |
| satellite clock residual | none (SA dithers the clock) | 0.3 m sigma, GM 2 h | -- |
| smoothness of the slow processes | GM on a 1 s grid (its 1 s steps are sigma sqrt(2 s / tau): 5 cm of ionosphere per second at tau 1 h) | the processes with tau >= 30 min on a 30 s grid, linearly interpolated: the same sigma and correlation at >= 30 s, a rate constant over 30 s (a few mm/s); the carrier and the Doppler see a smooth atmosphere | quiet-time rate-of-TEC noise is ~0.01 TECU (1.6 mm of L1 delay) at 1 s, far below the 1 s steps of a rough GM (engineering choice of 30 s, within the minutes over which TEC rate is correlated) |
| receiver clock | crystal S1 = 4e-19 s, S2 = 1.58e-18 1/s, starts at 0 | TCXO, random initial bias (+-0.5 ms) and frequency (+-0.5 ppm) | II.D.3, eq. 2.26-2.30, Table 2.1 |
| code noise | 1.5 m sigma, white (calibrated to Table 3.1; the text says 7.5 m, see below) | DLL thermal jitter at the true C/N0: sigma = lambda_c sqrt(B_L D / (2 c/n0) (1 + 2 / (T c/n0 (2 - D)))), B_L 0.5 Hz, D 0.1 chip, T 20 ms (0.26 m at 45 dB-Hz), white | II.D.6; Kaplan & Hegarty, Understanding GPS 2nd ed. ch. 5 (DLL thermal noise, Betz & Kolodziejski 2000, noncoherent early-minus-late power) |
| carrier noise | 3 mm white | PLL thermal jitter: sigma = lambda / (2 pi) sqrt(B_P / c/n0 (1 + 1 / (2 T c/n0))), B_P 15 Hz, T 20 ms (0.7 mm at 45 dB-Hz) | Kaplan & Hegarty ch. 5 (PLL thermal noise) |
| prStdev / cpStdev (RXM-RAWX) | from the profile's constant sigma | per measurement: the same DLL / PLL formulas at the *measured* C/N0 (true + 0.7 dB jitter), no multipath; prStdev 0.01 m 2^n, cpStdev 0.004 cycles n, the smallest n not below the estimate | u-blox M8 Receiver Description (UBX-13003221), RXM-RAWX |
| multipath, rover | none (seed II.D.5 explains why) | airborne: sigma = 0.13 + 0.53 exp(-el / 10 deg) m, GM tau 100 s; carrier 1 % | RTCA DO-229 Appendix J (airborne multipath of the 100 s smoothed code); tau = the 100 s smoothing time the curve assumes (engineering choice) |
| carrier slips | none | per tracked satellite 1e-4 /s, x10 below 35 dB-Hz; of the slips, a half cycle (+-1/2) 20 % (40 % below 35 dB-Hz), 1-5 whole cycles 30 %, the rest loss of lock (a new ambiguity); every slip restarts the lock time (RXM-RAWX locktime, RTCM DF013/DF402/DF407) | engineering choice: a Costas loop is stable every half cycle, so a slip it survives is a multiple of 1/2 cycle, more often single half cycles at low loop SNR (Kaplan & Hegarty ch. 5, Costas discriminator) |
| half-cycle ambiguity | none (halfCyc valid after 500 ms) | at lock the Costas loop sits on either half cycle (1/2 each); resolved at the first navigation preamble: the first subframe start (whole 6 s of GPS time) after bit synchronisation (1 s), plus TLM and HOW words (2 x 0.6 s) for parity: 2.2-8.2 s after lock; then halfCyc = 1, subHalfCyc = 1 if half a cycle was subtracted; also after a half-cycle slip | IS-GPS-200 (6 s subframes, 30-bit words at 50 bit/s, TLM preamble); u-blox M8 interface description (RXM-RAWX trkStat halfCyc / subHalfCyc); bit sync 1 s: Kaplan & Hegarty ch. 5 histogram method (engineering choice) |
| phase wind-up | none | Wu et al. (1993) eq. 7-9, continuous per satellite: satellite nominal yaw attitude (Sun from Montenbruck & Gill 2000 §3.3.2), rover antenna along the truth attitude, station antenna fixed north/west | Wu, Wu, Hajj, Bertiger & Lichten (1993), manuscripta geodaetica 18 |
| multipath, reference station | none | ground: sigma = a0 + a1 exp(-el / el0), a0 0.20 m, a1 0.42 m, el0 15.5 deg (0.50 m at 5 deg, 0.20 m at zenith), GM tau 300 s; carrier 1 % | DO-245A / GAD curve shape (el0 of GAD B), amplitudes for a single-antenna code-DGPS station; tau: static-antenna multipath repeats with the satellite geometry over minutes |

Random variations of the atmosphere: the seed's Simulink draws them white at every step (gain
0.125 for the ionosphere, 0.075 for the troposphere, III.A.2); its text (II.D.1.a) says "25 %
standard deviation" while the model's 0.125 makes 25 % the 2-sigma point, as for the
troposphere's 7.5 % / 15 %.  We follow the model (12.5 % sigma).  ``tau_s = 0`` means white.
The modern ionosphere is the broadcast model plus its real error: Klobuchar's algorithm was
designed to remove about half of the delay (RMS), so the truth differs from it by a slowly
varying scale and shape of that order.  Multipath ``mp_model``: "exp" is sigma = mp0
exp(-el / el0) for both roles (legacy), "do229" the airborne curve for the rover and the ground
curve for the reference station.

Thesis code noise: the seed's II.D.6 gives the receiver noise as 7.5 m, but its Table 3.1 (the
sigma of the differentially corrected pseudoranges with clocks off, 1.602-2.765 m over six
satellites) cannot come from two receivers with 7.5 m each: what DGPS leaves is the two
receivers' noise, sqrt(2) x 7.5 = 10.6 m.  The table is the measured result, so the profile is
calibrated to it: 1.5 m per receiver gives sqrt(2) x 1.5 = 2.1 m, inside the table's range
(tests/gnss/test_dgps_verification.py).  The per-satellite spread of the table (1.6 vs 2.8 m)
has no source in the seed's model (white noise of one sigma for all satellites) and is not
reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from archytas.gnss.atmosphere import SEED_IONO, IonoCoefficients

# Table 2.1 (seed, from Brown & Hwang): (h0, h_-1, h_-2)
ALLAN_TABLE_2_1 = {
    "crystal": (2e-19, 7e-21, 2e-20),
    "ovenized-crystal": (8e-20, 2e-21, 4e-23),
    "rubidium": (2e-20, 7e-24, 4e-29),
}


def clock_spectral_densities(standard: str) -> tuple[float, float]:
    """(S1 s, S2 1/s) of the two-state clock model (eq. 2.26) for a timing standard.

    The seed's crystal values (eq. 2.30: S1 = 4e-19, S2 = 1.58e-18) are S1 = 2 h0 and
    S2 = 8 pi^2 h_-2 of Table 2.1's crystal row (Brown & Hwang's S_f = h0/2, S_g = 2 pi^2 h_-2
    scaled by the seed's factor of four, eq. 2.29); the other rows use the same mapping, so that
    "crystal" reproduces eq. 2.30 exactly.  "tcxo" is not in the seed: values chosen for an Allan
    deviation of ~1e-10 at 1 s and ~6e-10 at 100 s, typical of GNSS-module TCXOs."""
    import math

    if standard == "crystal":
        return 4e-19, 1.58e-18  # eq. 2.30 exactly
    if standard == "tcxo":
        return 1e-20, 1e-20
    if standard == "none":
        return 0.0, 0.0
    h0, _hm1, hm2 = ALLAN_TABLE_2_1[standard]
    return 2.0 * h0, 8.0 * math.pi**2 * hm2


@dataclass(frozen=True)
class GnssProfile:
    name: str
    # ionosphere (seed eq. 2.18-2.24)
    iono_on: bool = True
    iono_coeffs: IonoCoefficients = SEED_IONO
    iono_obliquity: bool = True
    iono_random_frac: float = 0.125
    iono_random_tau_s: float = 0.0
    iono_shape_frac: float = 0.0  # per-satellite relative difference truth - broadcast, sigma
    iono_shape_tau_s: float = 3600.0
    iono_min_factor: float = 0.1  # truth >= this x broadcast (only with iono_shape_frac > 0)
    iono_gradient_sigma_m_per_m: float = 0.0  # vertical-delay gradient, sigma per axis
    iono_gradient_tau_s: float = 1800.0
    # troposphere (seed eq. 2.25)
    tropo_on: bool = True
    tropo_height_scaling: bool = False  # standard-atmosphere P, T at the receiver height
    tropo_random_frac: float = 0.075
    tropo_random_tau_s: float = 0.0
    tropo_refractivity_sigma: float = 0.0  # sigma_N of the refractivity anomaly, N-units
    tropo_refractivity_tau_s: float = 3600.0
    tropo_scale_height_m: float = 7600.0
    # Selective Availability (seed II.D.2)
    sa_on: bool = True
    sa_sigma_m: float = 5.0
    sa_tau_s: float = 180.0
    # ephemeris error (seed II.D.4), 1-sigma per axis
    eph_on: bool = True
    eph_radial_sigma_m: float = 0.25
    eph_along_sigma_m: float = 1.75
    eph_cross_sigma_m: float = 1.75
    eph_tau_s: float = 0.0
    # satellite clock residual after the broadcast polynomial
    satclk_sigma_m: float = 0.0
    satclk_tau_s: float = 7200.0
    # grid of the slow error processes (tau >= 30 min: atmosphere, ephemeris, satellite clock),
    # linearly interpolated between grid points
    slow_grid_s: float = 1.0
    # receiver clock (seed eq. 2.26-2.30)
    clock_on: bool = True
    clock_standard: str = "crystal"
    clock_init_bias_max_s: float = 0.0
    clock_init_drift_max: float = 0.0
    # receiver noise (seed II.D.6)
    code_sigma_m: float = 1.5  # thesis: calibrated to seed Table 3.1 (module doc)
    code_sigma_scale_cn0: bool = False  # sigma * sqrt(10^((45 - C/N0)/10))
    carrier_sigma_m: float = 0.003
    doppler_sigma_hz: float = 0.1
    # tracking-loop noise model (modern): code and carrier sigma from C/N0
    tracking_loop: bool = False
    dll_bandwidth_hz: float = 0.5
    dll_spacing_chips: float = 0.1
    pll_bandwidth_hz: float = 15.0
    predetection_s: float = 0.020
    # multipath (not in the seed)
    mp_on: bool = False
    mp_code_m: float = 0.0
    mp_el0_deg: float = 12.0
    mp_tau_s: float = 60.0
    mp_carrier_frac: float = 0.01
    mp_model: str = "exp"  # "exp" (mp_code_m, mp_el0_deg, mp_tau_s) | "do229"
    mp_air_a0_m: float = 0.13  # DO-229 Appendix J
    mp_air_a1_m: float = 0.53
    mp_air_el0_deg: float = 10.0
    mp_air_tau_s: float = 100.0
    mp_gnd_a0_m: float = 0.20  # GAD-shaped ground curve
    mp_gnd_a1_m: float = 0.42
    mp_gnd_el0_deg: float = 15.5
    mp_gnd_tau_s: float = 300.0
    # C/N0 by elevation
    cn0_zenith_dbhz: float = 48.0
    cn0_horizon_drop_db: float = 16.0
    cn0_sigma_db: float = 0.7
    # tracking
    slip_rate_per_s: float = 0.0  # random cycle slips (x slip_weak_factor below slip_weak_cn0)
    ms_clock_jumps: bool = True  # u-blox style: keep |bias| <= 0.5 ms by 1 ms jumps (clkReset)
    slip_weak_cn0_dbhz: float = 35.0
    slip_weak_factor: float = 10.0
    # what a slip is (the rest of the slips are losses of lock: a new ambiguity); modern only
    slip_half_frac: float = 0.0  # +-1/2 cycle (Costas loop), strong signal
    slip_half_frac_weak: float = 0.0  # below slip_weak_cn0_dbhz
    slip_small_frac: float = 0.0  # +-1 .. slip_small_max_cycles whole cycles, lock kept
    slip_small_max_cycles: int = 5
    # Costas half-cycle ambiguity until the navigation-message preamble (False: the seed's
    # "halfCyc valid after 500 ms of lock", no half-cycle offset)
    half_cycle_model: bool = False
    bit_sync_s: float = 1.0  # bit synchronisation after lock
    nav_word_s: float = 0.6  # one 30-bit navigation word at 50 bit/s (IS-GPS-200)
    subframe_s: float = 6.0  # subframes start at whole 6 s of GPS time (IS-GPS-200)
    # carrier-phase wind-up of the RHCP signal (Wu et al. 1993)
    windup_on: bool = False


THESIS_1994 = GnssProfile(name="thesis-1994")

MODERN = GnssProfile(
    name="modern",
    iono_random_frac=0.45,
    iono_random_tau_s=3600.0,
    iono_shape_frac=0.20,
    iono_shape_tau_s=3600.0,
    iono_gradient_sigma_m_per_m=4e-6,
    iono_gradient_tau_s=1800.0,
    tropo_height_scaling=True,
    tropo_refractivity_sigma=10.0,
    tropo_refractivity_tau_s=3600.0,
    tropo_random_frac=0.02,
    tropo_random_tau_s=3600.0,
    sa_on=False,
    eph_radial_sigma_m=0.05,
    eph_along_sigma_m=0.3,
    eph_cross_sigma_m=0.3,
    eph_tau_s=7200.0,
    satclk_sigma_m=0.3,
    slow_grid_s=30.0,
    clock_standard="tcxo",
    clock_init_bias_max_s=0.5e-3,
    clock_init_drift_max=0.5e-6,
    code_sigma_m=0.3,
    code_sigma_scale_cn0=True,
    carrier_sigma_m=0.002,
    doppler_sigma_hz=0.05,
    tracking_loop=True,
    mp_on=True,
    mp_code_m=0.8,
    mp_model="do229",
    slip_rate_per_s=1e-4,
    slip_half_frac=0.2,
    slip_half_frac_weak=0.4,
    slip_small_frac=0.3,
    half_cycle_model=True,
    windup_on=True,
)

PROFILES = {p.name: p for p in (THESIS_1994, MODERN)}


def get_profile(name: str, **overrides) -> GnssProfile:
    """A named profile, with optional field overrides (e.g. ``clock_on=False``)."""
    try:
        p = PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown GNSS profile {name!r}; profiles: {', '.join(PROFILES)}") from None
    return replace(p, **overrides) if overrides else p
