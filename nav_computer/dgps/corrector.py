"""``DgpsCorrector``: the base messages in, the rover epochs corrected out (package
docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from archytas.contracts.rtcm3 import GpsEphemerisMsg, RtcmObservations, StationPosition
from archytas.contracts.ubx import GNSS_ID_GPS, IonoUtc, RawxEpoch
from archytas.frames import C_MPS, ecef_to_geodetic
from archytas.gnss.ephemeris import Ephemeris, EphemerisSet, sat_states_for_receiver
from nav_computer.dgps.base import (
    BaseClockCarry,
    BaseClockSmoother,
    BaseCorrections,
    CorrectionRates,
)
from nav_computer.dgps.carrier import (
    CARRIER_MP_FRACTION,
    BaseCarrierTrack,
    RoverCarrierArcs,
    cp_sigma_from_std_idx,
    lock_seconds,
)
from nav_computer.dgps.geometry import AtmosphereFn, az_el
from nav_computer.dgps.sigma import DgpsSigmaModel, ReportedPrSigma
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.types import GnssEpoch, SatObservation

RX_CLOCK_RETAG_S = 1e-6  # above this receiver clock offset the orbits are evaluated at t - b


@dataclass
class DgpsStats:
    base_epochs: int = 0
    base_epochs_unusable: int = 0  # no 1005 yet or no ephemeris
    rover_epochs: int = 0
    rover_epochs_dgps: int = 0
    rover_epochs_standalone: int = 0
    rover_epochs_dropped: int = 0  # fewer than 4 usable satellites
    sats_no_ephemeris: int = 0
    sats_no_correction: int = 0
    sats_below_mask: int = 0
    ephemerides: int = 0
    max_age_used_s: float = 0.0
    epochs_retagged: int = 0  # receiver clock offset > RX_CLOCK_RETAG_S: orbits at t_tag - b
    pr_sigma_rises: int = 0  # prStdev reports taken at once, not averaged (ReportedPrSigma)
    age_hist: dict = field(default_factory=dict)


class DgpsCorrector:
    """Owns the base-station state and turns rover RAWX epochs into ``GnssEpoch``s."""

    def __init__(self, max_age_s: float = 20.0, elev_mask_rad: float = math.radians(5.0),
                 use_dgps: bool = True, atmosphere: AtmosphereFn | None = None,
                 dgps_sigma_m: float = 0.5, standalone_sigma_m: float = 5.0,
                 ref_week: int = 0, rx_code_sigma_m: float = 0.0,
                 clock_s1_s: float = 4e-19, clock_s2_per_s: float = 1.58e-18):
        self.max_age_s = max_age_s
        self.elev_mask_rad = elev_mask_rad
        self.use_dgps = use_dgps
        self.atmosphere = atmosphere
        self.dgps_sigma_m = dgps_sigma_m
        self.standalone_sigma_m = standalone_sigma_m
        self.ref_week = ref_week
        self.base_pos_ecef_m: np.ndarray | None = None
        self.station_id: int | None = None
        self.ephemerides: dict[int, Ephemeris] = {}
        self.iono: IonoUtc | None = None
        self.corrections: BaseCorrections | None = None
        self.mode: str = "none"  # "none" (no epoch yet) | "dgps" | "standalone"
        self.stats = DgpsStats()
        self.sigma_model = DgpsSigmaModel(dgps_sigma_m)
        # prStdev per satellite, de-quantized; the datasheet's code noise under it (NavParams)
        self.pr_sigma = ReportedPrSigma(floor_m=rx_code_sigma_m)
        self._rates = CorrectionRates()
        self._clock = BaseClockCarry()
        # the clock removed from the corrections: the carried one, smoothed as a clock (the
        # nav computer's clock densities, EstimatorConfig clock_s1_s / clock_s2_per_s)
        self._clock_smooth = BaseClockSmoother(clock_s1_s, clock_s2_per_s)
        self.base_carrier = BaseCarrierTrack()
        self.rover_arcs = RoverCarrierArcs()
        self._es_cache: dict[tuple, EphemerisSet] = {}

    # ------------------------------------------------------------------ base side
    def on_station(self, msg: StationPosition) -> None:
        self.base_pos_ecef_m = np.array(msg.arp_ecef_m, dtype=float)
        self.station_id = msg.station_id

    def on_ephemeris(self, msg: GpsEphemerisMsg) -> None:
        eph = msg.to_ephemeris(self.ref_week)
        self.ephemerides[eph.prn] = eph
        self.stats.ephemerides += 1

    def on_iono(self, msg: IonoUtc) -> None:
        if msg.iono_valid:
            self.iono = msg

    def _eph_set(self, prns: list[int]) -> EphemerisSet:
        key = tuple((p, self.ephemerides[p].iode, self.ephemerides[p].toe_s) for p in prns)
        es = self._es_cache.get(key)
        if es is None:
            if len(self._es_cache) > 8:
                self._es_cache.clear()
            es = self._es_cache[key] = EphemerisSet([self.ephemerides[p] for p in prns])
        return es

    def _models(self, t_s: float, rx: np.ndarray, sat_pos: np.ndarray,
                iono: IonoUtc | None) -> tuple[np.ndarray, np.ndarray]:
        az, el = az_el(rx, sat_pos)
        if self.atmosphere is None:
            return np.zeros(len(el)), el
        lat, lon, alt = ecef_to_geodetic(rx)
        iono, tropo = self.atmosphere(t_s, float(lat), float(lon), float(alt), az, el, iono)
        return np.asarray(iono) + np.asarray(tropo), el

    def _tropo(self, t_s: float, rx: np.ndarray, sat_pos: np.ndarray) -> np.ndarray:
        """The tropospheric model alone (the carrier's: the ionosphere advances the phase)."""
        az, el = az_el(rx, sat_pos)
        if self.atmosphere is None:
            return np.zeros(len(el))
        lat, lon, alt = ecef_to_geodetic(rx)
        _, tropo = self.atmosphere(t_s, float(lat), float(lon), float(alt), az, el, None)
        return np.asarray(tropo, dtype=float)

    def on_base_message(self, msg, t_s: float, late: bool = False) -> bool:
        """One reference-station message measured at ``t_s``; True when it was an observation
        epoch that updated the corrections.  ``late``: it arrived behind the fusion horizon --
        the corrections are a table the rover epochs look up, not estimator state, so a late one
        is still used, at once, if newer than the table's (its age then shows the delay)."""
        if isinstance(msg, RtcmObservations):
            cur = self.corrections
            if late and cur is not None and t_s <= cur.t_s:
                return False
            self.on_base_obs(msg, t_s)
            return True
        if isinstance(msg, StationPosition):
            self.on_station(msg)
        elif isinstance(msg, GpsEphemerisMsg):
            self.on_ephemeris(msg)
        return False

    def on_base_obs(self, msg: RtcmObservations, t_s: float) -> BaseCorrections | None:
        self.stats.base_epochs += 1
        if self.base_pos_ecef_m is None:
            self.stats.base_epochs_unusable += 1
            return None
        obs = [s for s in msg.sats if s.prn in self.ephemerides and math.isfinite(s.pr_m)]
        if not obs:
            self.stats.base_epochs_unusable += 1
            return None
        obs.sort(key=lambda s: s.prn)
        prns = [s.prn for s in obs]
        es = self._eph_set(prns)
        pr = np.array([s.pr_m for s in obs])
        ss = self._sat_states(es, t_s, self.base_pos_ecef_m, pr)
        model, _ = self._models(t_s, self.base_pos_ecef_m, ss.pos_ecef_m, self.iono)
        delta = pr + C_MPS * ss.clock_s - model - ss.range_m  # the seed's DELTAS
        raw = {p: float(d) for p, d in zip(prns, delta, strict=False)}
        carried = self._clock.update(raw)
        clock = self._clock_smooth.update(t_s, carried)
        d_m = {p: raw[p] - clock for p in prns}
        iode = {p: self.ephemerides[p].iode for p in prns}
        _, el = az_el(self.base_pos_ecef_m, ss.pos_ecef_m)
        # the carrier's term for RTK (dgps.carrier): phaserange + c dt_sv - T - rho
        tropo_b = self._tropo(t_s, self.base_pos_ecef_m, ss.pos_ecef_m)
        phi: dict[int, float] = {}
        cmc: dict[int, float] = {}
        for k, s in enumerate(obs):
            if s.phaserange_m is not None and math.isfinite(s.phaserange_m) \
                    and not getattr(s, "half_cycle", False):
                phi[s.prn] = float(s.phaserange_m + C_MPS * ss.clock_s[k] - tropo_b[k]
                                   - ss.range_m[k])
                cmc[s.prn] = float(s.phaserange_m - s.pr_m)
        phase = self.base_carrier.update(t_s, phi, cmc, {s.prn: lock_seconds(s) for s in obs})
        self.corrections = BaseCorrections(
            t_s=t_s,
            delta_m=d_m,
            iode=iode,
            raw_delta_m=raw,
            base_clock_m=clock,
            iono=self.iono,
            rate=self._rates.update(t_s, d_m, iode),
            base_el_rad={p: float(e) for p, e in zip(prns, el, strict=False)},
            phase=phase,
        )
        return self.corrections

    def _sat_states(self, es: EphemerisSet, t_tag_s: float, rx: np.ndarray, pr_m: np.ndarray):
        """Satellite states for a receiver whose time tag ``t_tag_s`` is on its own clock: the
        clock offset b (median of PR + c dt_sv - range, over c) moves the reception time to
        t_tag - b when |b| > RX_CLOCK_RETAG_S (module docstring)."""
        ss = sat_states_for_receiver(es, t_tag_s, rx)
        b_s = float(np.median(pr_m + C_MPS * ss.clock_s - ss.range_m)) / C_MPS
        if abs(b_s) > RX_CLOCK_RETAG_S:
            self.stats.epochs_retagged += 1
            ss = sat_states_for_receiver(es, t_tag_s - b_s, rx)
        return ss

    def correction_age_s(self, t_s: float) -> float | None:
        return None if self.corrections is None else t_s - self.corrections.t_s

    # ------------------------------------------------------------------ rover side
    def correct(self, rawx: RawxEpoch, t_s: float, approx_pos_ecef_m: np.ndarray) -> GnssEpoch | None:
        """The rover epoch, DGPS-corrected (or standalone when corrections are stale)."""
        self.stats.rover_epochs += 1
        sel = self._select(rawx, t_s)
        if sel is None:
            self.stats.rover_epochs_dropped += 1
            return None
        have_eph, fresh, age = sel
        corr = self.corrections if fresh else None
        prns = [m.sv_id for m in have_eph]
        es = self._eph_set(prns)
        rx = np.asarray(approx_pos_ecef_m, dtype=float)
        pr_raw = np.array([m.pr_m for m in have_eph])
        ss = self._sat_states(es, t_s, rx, pr_raw)
        model, el = self._models(t_s, rx, ss.pos_ecef_m, corr.iono if corr else self.iono)
        pr = pr_raw + C_MPS * ss.clock_s - model
        sig_rx = self.pr_sigma.sigma_m(t_s, prns, [m.pr_std_idx for m in have_eph])
        self.stats.pr_sigma_rises = self.pr_sigma.rises
        if corr is not None and age is not None:
            pred = [corr.predicted(p, float(age)) for p in prns]
            pr = pr - np.array([d for d, _ in pred])
            self.sigma_model.floor_m = self.dgps_sigma_m
            sigma, sigma_corr = self.sigma_model.components(
                sig_rx, el, np.array([corr.base_el_rad.get(p, e) for p, e in zip(prns, el, strict=False)]),
                np.array([v for _, v in pred]), rx, self.base_pos_ecef_m)
        else:
            # residual atmosphere of the broadcast models (seed: 25 % iono, 7.5 % tropo random)
            sigma_corr = np.sqrt(self.standalone_sigma_m**2 + (0.25 * model) ** 2)
            sigma = np.sqrt(sig_rx**2 + sigma_corr**2)
        # range-rate correction (RTCM SC-104 RRC): the range rate of PR - D is rr - Ddot, and
        # -lambda x Doppler = rr, so the Doppler moves by +Ddot / lambda (removes what the
        # corrections' rate holds common to both receivers: SA's dither in 1994)
        rrc = (np.array([corr.rate.get(p, (0.0, 0.0))[0] for p in prns]) if corr is not None
               else np.zeros(len(prns)))
        # the carrier gets the same corrections as the code (SV clock, models, DGPS delta), so
        # that code minus carrier is the raw one (constant + 2 iono + noise: Hatch-smoothable)
        corr_cycles = (pr - pr_raw) / L1_WAVELENGTH_M
        sd = self._carrier_sd(have_eph, corr, age, t_s, rx, ss, el)
        sats = []
        for k, m in enumerate(have_eph):
            if el[k] < self.elev_mask_rad:
                self.stats.sats_below_mask += 1
                continue
            sats.append(SatObservation(
                prn=m.sv_id,
                sat_pos_ecef_m=ss.pos_ecef_m[k].copy(),
                sat_vel_ecef_mps=ss.vel_ecef_mps[k].copy(),
                pseudorange_m=float(pr[k]),
                sigma_m=float(sigma[k]),
                elevation_rad=float(el[k]),
                doppler_hz=float(m.do_hz) + float(rrc[k]) / L1_WAVELENGTH_M,
                carrier_cycles=float(m.cp_cycles + corr_cycles[k]) if m.cp_valid else None,
                cn0_dbhz=float(m.cno_dbhz),
                sigma_correlated_m=float(sigma_corr[k]),
                **sd.get(m.sv_id, {}),
            ))
        if len(sats) < 4:
            self.stats.rover_epochs_dropped += 1
            return None
        self._count(fresh, age)
        return GnssEpoch(t_s=t_s, sats=tuple(sats), differential=fresh,
                         correction_age_s=float(age) if age is not None else None,
                         clock_reset=bool(rawx.clk_reset))

    def _carrier_sd(self, meas, corr: BaseCorrections | None, age: float | None, t_s: float,
                    rx: np.ndarray, ss, el: np.ndarray) -> dict[int, dict]:
        """The single-differenced carrier of each satellite that has one (dgps.carrier), as
        SatObservation fields; its sigma: both receivers' carrier noise (the rover's cpStdev,
        the station's taken alike: RTCM 1004 carries none), carrier multipath at
        ``CARRIER_MP_FRACTION`` of the code's models (``DgpsSigmaModel``), and the atmosphere's
        decorrelation over the baseline (the correlated part, as for the code)."""
        arcs = [self.rover_arcs.arc(m) for m in meas]  # every epoch: the arcs see every lock
        if corr is None or age is None or not corr.phase or self.base_pos_ecef_m is None:
            return {}
        tropo_r = self._tropo(t_s, rx, ss.pos_ecef_m)
        base_el = np.array([corr.base_el_rad.get(m.sv_id, e) for m, e in
                            zip(meas, el, strict=False)])
        sig_cp = np.array([cp_sigma_from_std_idx(m.cp_std_idx) for m in meas])
        mp_air, gnd, atm = self.sigma_model.parts(el, base_el, rx, self.base_pos_ecef_m)
        white = np.sqrt(2.0 * sig_cp**2 + CARRIER_MP_FRACTION**2 * (mp_air**2 + gnd))
        out: dict[int, dict] = {}
        for k, m in enumerate(meas):
            bp = corr.phase.get(m.sv_id)
            if bp is None or arcs[k] is None:
                continue
            phi_r = m.cp_cycles * L1_WAVELENGTH_M + C_MPS * float(ss.clock_s[k]) \
                - float(tropo_r[k])
            out[m.sv_id] = {
                "carrier_sd_m": float(phi_r - (bp.phi_m + bp.rate_mps * float(age))),
                "carrier_sd_sigma_m": float(white[k]),
                "carrier_sd_corr_sigma_m": float(atm[k]),
                "carrier_arc": (int(arcs[k]) << 24) | (bp.arc & 0xFFFFFF),
            }
        return out

    def _select(self, rawx: RawxEpoch, t_s: float):
        """The GPS measurements to use (valid, with an ephemeris; with a correction of the same
        IODE when corrections are fresh), whether they are, and the corrections' age; None with
        fewer than 4."""
        meas = [m for m in rawx.meas if m.gnss_id == GNSS_ID_GPS and m.pr_valid
                and math.isfinite(m.pr_m) and m.pr_m > 0.0]
        have_eph = [m for m in meas if m.sv_id in self.ephemerides]
        self.stats.sats_no_ephemeris += len(meas) - len(have_eph)
        have_eph.sort(key=lambda m: m.sv_id)
        if len(have_eph) < 4:
            return None
        age = self.correction_age_s(t_s)
        corr = self.corrections
        fresh = (self.use_dgps and corr is not None and age is not None
                 and -1e-6 <= age <= self.max_age_s)
        if fresh and corr is not None:
            usable = [m for m in have_eph if m.sv_id in corr.delta_m
                      and corr.iode[m.sv_id] == self.ephemerides[m.sv_id].iode]
            self.stats.sats_no_correction += len(have_eph) - len(usable)
            if len(usable) < 4:
                fresh = False
            else:
                have_eph = usable
        return have_eph, fresh, age

    def _count(self, fresh: bool, age: float | None) -> None:
        self.mode = "dgps" if fresh else "standalone"
        if fresh and age is not None:
            self.stats.rover_epochs_dgps += 1
            self.stats.max_age_used_s = max(self.stats.max_age_used_s, float(age))
            b = str(int(math.floor(max(0.0, float(age)))))
            self.stats.age_hist[b] = self.stats.age_hist.get(b, 0) + 1
        else:
            self.stats.rover_epochs_standalone += 1
