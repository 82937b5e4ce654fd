"""Differential GPS corrections, the seed's "DELTAS" (III.A-B), formed in the nav computer from
what the reference station sends over the air (RTCM 1005 + 1019 + 1004), applied to the rover's
RXM-RAWX pseudoranges by satellite.

Base side, at each base epoch t_b, for every satellite i with a broadcast ephemeris (1019):

    sat_i      = satellite position at transmit time, rotated into the reception frame (Sagnac),
                 IS-GPS-200 Table 20-IV via ``archytas.gnss.ephemeris.sat_states_for_receiver``
    rho_i      = |sat_i - ARP|, ARP the surveyed position of the 1005 (never the scenario's)
    delta_i    = PR_i + c dt_sv_i - A_i(base) - rho_i          (seed III.A "DELTAS": the error in
                 the base pseudorange, after the same "correct Pseudoranges" step as the aircraft:
                 broadcast SV clock and the seed's atmosphere models A = iono + tropo)
    c b_base   = the base clock, common to all delta_i (``BaseClockCarry``): each satellite keeps
                 the offset it had against the clock when it joined, and the clock is the mean of
                 delta_i - offset_i.  Over a fixed set that telescopes (its error stays one
                 epoch's mean noise; a running median of the changes random-walks: 5.7 sigma
                 after 260 epochs); a satellite rising or setting does not step it, and one
                 satellite's own step (a constellation clock step, a new bad broadcast orbit) is
                 set aside and that satellite re-joins, instead of leaking 1/n of the step into
                 every correction.  The common-mode term left is absorbed by the rover's clock.
    D_i        = delta_i - c b_base                              (the correction sent to the rover)
    Ddot_i     = least-squares slope of D_i over the last ``RATE_WINDOW_EPOCHS`` base epochs with
                 the same IODE (RTCM SC-104's range-rate correction, formed here from successive
                 1004s; RTCM 3 sends none)

Rover side, at a rover epoch t_r, with the latest base epoch t_b <= t_r (its age t_r - t_b):

    PR_corr_i  = PR_i + c dt_sv_i - A_i(rover) - (D_i + Ddot_i (t_r - t_b))   (mode "dgps")
    rr_corr_i  = -lambda Doppler_i - Ddot_i                      (the range rate, alike)

and its 1-sigma (``DgpsSigmaModel``): the rover's own noise estimate (RXM-RAWX prStdev) and the
airborne multipath of RTCA DO-229 J.2.4, the ground station's error after the GBAS ground
accuracy curve (no sigma in RTCM 1004), the troposphere and ionosphere decorrelation over the
baseline (RTCA DO-253: refractivity uncertainty with the height difference, vertical ionospheric
gradient with the distance), and the correction's age (the prediction variance of its rate).

so satellite position, SV clock, SA, ephemeris and atmospheric errors common to both receivers
cancel (seed III.B) and what is left is the two receivers' noise, multipath, the atmosphere's
decorrelation over the baseline and the clock difference (an estimator state).  When the
corrections are older than ``max_age_s`` (10-30 s, coast guard DGPS practice), or fewer than four
satellites have one, the epoch goes out standalone: PR + c dt_sv - A(rover) with the broadcast
coefficients (AID-HUI) -- mode "standalone", and the change is reported (``mode_changed``).
Satellites whose ephemeris has not been received over the air are never used.

Receiver time tags: a receiver's measurement time is its own clock's (u-blox RXM-RAWX rcvTow),
so with a clock offset b the satellites must be placed at t_tag - b (RTKLIB's transmit time
t_tag - PR/c does this implicitly).  ``_sat_states`` estimates b from the epoch itself (median of
PR + c dt_sv - range over c) and, when |b| > ``RX_CLOCK_RETAG_S``, evaluates the orbits again at
t_tag - b: an unannounced 1 ms clock jump would otherwise misplace every satellite by ~4 m along
its orbit (range errors up to |range rate| x 1 ms ~ 0.8 m, different per satellite).
"""

from nav_computer.dgps.base import (
    RATE_WINDOW_EPOCHS,
    BaseClockCarry,
    BaseCorrections,
    CorrectionRates,
    robust_inliers,
)
from nav_computer.dgps.corrector import RX_CLOCK_RETAG_S, DgpsCorrector, DgpsStats
from nav_computer.dgps.geometry import AtmosphereFn, az_el, broadcast_atmosphere, dops
from nav_computer.dgps.sigma import DgpsSigmaModel, pr_sigma_from_std_idx

__all__ = [
    "AtmosphereFn",
    "BaseClockCarry",
    "BaseCorrections",
    "CorrectionRates",
    "DgpsCorrector",
    "DgpsSigmaModel",
    "DgpsStats",
    "RATE_WINDOW_EPOCHS",
    "RX_CLOCK_RETAG_S",
    "az_el",
    "broadcast_atmosphere",
    "dops",
    "pr_sigma_from_std_idx",
    "robust_inliers",
]
