"""Single-differenced L1 carrier phase for RTK (rover minus reference station), from what the
wires carry: the rover's RXM-RAWX carrier and lock flags, the station's RTCM phaserange and its
lock-time indicator.

Base side, at each base epoch t_b, for every satellite i with a valid phaserange:

    phi_i(t_b)   = L_i + c dt_sv_i - T_i(base) - rho_i       (metres; L the phaserange, T the
                   tropospheric model at the station's height; no ionospheric model: over a short
                   baseline it cancels, what does not is in the sigma)
    rate_i       = (phi_i(t_b) - phi_i(t_b')) / (t_b - t_b') over the same arc (satellite clock
                   and atmosphere change; base clock drift, common to all satellites, cancels in
                   the double difference)

RTCM 10403.3 DF012 keeps the phaserange within +-262 m of the pseudorange by whole 1500-cycle
steps: a change of phi_i near a multiple of 1500 cycles is that roll-over, undone here (RTKLIB
does the same, rtcm3.c adjcp).  A lock-time indicator (DF013) lower than at the previous epoch
means the station lost lock: a new base arc.  A phase an MSM flags with an unresolved
half-cycle ambiguity (DF420) is not used (a 1004 sends none until it is resolved).

Rover side, at a rover epoch t_r (age a = t_r - t_b):

    sd_i = L_r,i + c dt_sv_i - T_i(rover) - (phi_i(t_b) + rate_i a)
         = rho_r,i + c (b_r - b_b) + lambda (N_r,i - N_b,i) + noise + multipath + residual atmosphere

Used only with the rover's carrier valid and its half cycle resolved (RXM-RAWX trkStat cpValid
and halfCyc); the rover arc changes when its lock time restarts or its half-cycle flags change
(u-blox M8 interface description, RXM-RAWX).  The double difference sd_i - sd_ref removes both
clocks; its ambiguity is an integer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from archytas.contracts.rtcm3 import PHASE_ROLLOVER_M, lock_time_min_s
from archytas.contracts.ubx import RawxMeasurement
from archytas.gnss.ephemeris import L1_WAVELENGTH_M

# carrier multipath as a fraction of the code's: the carrier's error is bounded by lambda / 4
# (4.8 cm at L1) where the code's is metres; 1/100 is the usual ratio (Braasch, "Multipath
# effects", GPS: Theory and Applications vol. I ch. 14, 1996: centimetres against metres)
CARRIER_MP_FRACTION = 0.01
CP_SIGMA_FLOOR_M = 0.002  # 2 mm: a PLL's thermal noise at 45-50 dB-Hz (Kaplan & Hegarty 2006, 5.6)


@dataclass(frozen=True)
class BasePhase:
    """The station's carrier term of one satellite at one base epoch."""

    phi_m: float
    rate_mps: float
    arc: int


class BaseCarrierTrack:
    """phi_i, its rate and arc per satellite, epoch after epoch (module docstring).  The DF012
    roll-over is found on the code-minus-carrier L - PR (a clock jump of the station moves both
    alike) and undone by a per-arc offset of whole 1500-cycle steps."""

    def __init__(self) -> None:
        # prn -> (t, phi corrected, L - PR raw, roll-over offset, lock s, arc)
        self._last: dict[int, tuple[float, float, float, float, float, int]] = {}
        self.rollovers = 0
        self.slips = 0

    def update(self, t_s: float, phi_m: dict[int, float], cmc_m: dict[int, float],
               lock_s: dict[int, float]) -> dict[int, BasePhase]:
        """``phi_m``: phaserange + c dt_sv - T - rho; ``cmc_m``: phaserange - pseudorange;
        ``lock_s``: the minimum lock time the message's indicator guarantees (``lock_seconds``)."""
        out: dict[int, BasePhase] = {}
        last = self._last
        for prn in [p for p in last if p not in phi_m]:
            del last[prn]  # not tracked this epoch: a new arc when it returns
        for prn, phi in phi_m.items():
            lock = lock_s.get(prn, 0.0)
            cmc = cmc_m[prn]
            prev = last.get(prn)
            rate, offset = 0.0, 0.0
            if prev is None or lock < prev[4] or t_s <= prev[0]:
                self.slips += 1
                arc = self.slips
            else:
                arc, offset = prev[5], prev[3]
                k = round((cmc - prev[2]) / PHASE_ROLLOVER_M)
                if k != 0:  # DF012 roll-over: whole 1500-cycle steps
                    offset -= k * PHASE_ROLLOVER_M
                    self.rollovers += 1
                rate = (phi + offset - prev[1]) / (t_s - prev[0])
            last[prn] = (t_s, phi + offset, cmc, offset, lock, arc)
            out[prn] = BasePhase(phi + offset, rate, arc)
        return out


def lock_seconds(obs) -> float:
    """The minimum lock time of one ``RtcmSatObs``: decoded by the message's own table (1004
    DF013, MSM DF402 / DF407) when the decoder gives it, else DF013's."""
    s = getattr(obs, "lock_time_s", math.nan)
    return float(s) if math.isfinite(s) else lock_time_min_s(obs.lock_indicator)


class RoverCarrierArcs:
    """The rover's carrier arcs from its own flags: a new arc when the lock time restarts or a
    half-cycle flag changes; no usable carrier while it is invalid or its half cycle unresolved."""

    def __init__(self) -> None:
        self._state: dict[int, tuple[int, bool, bool, int]] = {}  # prn -> lock, half, sub, arc
        self._arcs = 0

    def arc(self, m: RawxMeasurement) -> int | None:
        """The arc of this measurement's carrier, None when it is not usable for RTK."""
        prev = self._state.get(m.sv_id)
        if not m.cp_valid:
            self._state.pop(m.sv_id, None)
            return None
        if prev is None or m.locktime_ms < prev[0] or m.half_cyc != prev[1] \
                or m.sub_half_cyc != prev[2]:
            self._arcs += 1
            arc = self._arcs
        else:
            arc = prev[3]
        self._state[m.sv_id] = (m.locktime_ms, m.half_cyc, m.sub_half_cyc, arc)
        return arc if m.half_cyc else None


def cp_sigma_from_std_idx(idx: int) -> float:
    """RXM-RAWX cpStdev: 0.004 cycles * n (u-blox M8 interface description), in metres, at
    least ``CP_SIGMA_FLOOR_M``."""
    return max(0.004 * int(idx) * L1_WAVELENGTH_M, CP_SIGMA_FLOOR_M)
