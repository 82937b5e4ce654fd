"""Rover receiver node: ``python -m emulators.gps_receiver``.

Reads the truth antenna state on ``keys.TRUTH``, runs ``archytas.gnss.receiver.Receiver`` (role
"rover") at ``scenario.gnss.rate_hz`` exactly on GPS-time epoch boundaries, and publishes each
UBX frame as one Zenoh sample on ``keys.ROVER_UBX`` (reliable, blocking).  Per epoch, in order:
[AID-HUI on the first epoch and every 30 s], RXM-RAWX, [RXM-SFRBX: one per tracked satellite
per LNAV subframe completed at this epoch, ``RoverUbxEncoder._subframes``], NAV-CLOCK, NAV-SAT,
NAV-TIMEGPS, NAV-DOP, NAV-STATUS, NAV-VELNED, NAV-PVT (NAV-PVT closes the epoch, as u-blox receivers end their epoch output with it by default
order).  NAV-DOP is computed from the same satellites and weights as NAV-PVT's pDOP (every
tracked satellite, unweighted), with its north and east parts; NAV-PVT's ``hMSL`` is the fix's
ellipsoid height minus the EGM96 undulation (``archytas.geoid``), or the ellipsoid height with a
warning when no grid is installed (``report()["geoid"]`` says which).
RXM-RAWX prStdev / cpStdev are per measurement: the receiver's own sigma estimate from its
measured C/N0 (``Measurement.pr_sigma_m`` / ``cp_sigma_cycles``), quantized to the message's
scale.  AID-HUI carries the broadcast ionosphere coefficients, never the truth's.

Faults (docs/faults.md): ``RoverEmulator`` owns a ``FaultBoard("gps_receiver")``;
signal faults act inside the receiver (``Receiver.attach_faults``: satellite clock, bad
broadcast ephemeris in its own fix, sky mask following heading and bank from truth, SA,
ionospheric storm, multipath burst, receiver clock jump, spoofing, stuck, off = loss of lock),
the link faults (off, garbage, slow, delayed, intermittent, partition) in the
``FaultyPublisher`` around the UBX publisher.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from datetime import timedelta
from typing import TYPE_CHECKING

import numpy as np

from archytas.contracts import keys, ubx
from archytas.faults import FaultBoard, rng_for
from archytas.faults.zenoh_link import FaultyPublisher
from archytas.frames import C_MPS, ecef_to_enu_matrix
from archytas.gnss.receiver import Receiver, ReceiverEpoch
from archytas.gpstime import GPSTime, gps_utc_leap_s

if TYPE_CHECKING:
    from archytas.geoid import GeoidGrid

AID_HUI_PERIOD_S = 30.0


def _std_index_pow2(sigma: float, lsb: float) -> int:
    """The n whose lsb * 2^n is nearest the sigma on a log scale, in 0..15 (prStdev
    0.01 m * 2^n, doStdev 0.002 Hz * 2^n, u-blox M8 interface description, RXM-RAWX): the
    reported sigma is within a factor sqrt(2) of the receiver's estimate either way (rounding
    up would report up to twice the estimate, a filter weighting by it then pessimistic)."""
    return int(min(15, max(0, round(math.log2(max(sigma, lsb) / lsb)))))


def pr_std_index(pr_sigma_m: float) -> int:
    """RXM-RAWX prStdev index of a code sigma (m): 0.01 m * 2^n."""
    return _std_index_pow2(pr_sigma_m, 0.01)


def dops_enu(el_rad, az_rad) -> tuple[float, ...]:
    """(gDOP, pDOP, tDOP, vDOP, hDOP, nDOP, eDOP) of unit lines of sight (e, n, u) =
    (cos el sin az, cos el cos az, sin el): G rows (-e, -n, -u, 1), Q = (G^T G)^-1, each DOP the
    root of its diagonal (sums for g, p, h), as ``archytas.gnss.geometry.dop``; NaN below four
    satellites, infinite on a singular geometry."""
    el = np.asarray(el_rad, float)
    az = np.asarray(az_rad, float)
    if el.size < 4:
        return (math.nan,) * 7
    u = np.column_stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    g = np.hstack([-u, np.ones((len(u), 1))])
    try:
        q = np.diag(np.linalg.inv(g.T @ g))
    except np.linalg.LinAlgError:
        return (math.inf,) * 7
    qe, qn, qu, qt = (float(x) for x in q)
    return (math.sqrt(qe + qn + qu + qt), math.sqrt(qe + qn + qu), math.sqrt(qt), math.sqrt(qu),
            math.sqrt(qe + qn), math.sqrt(qn), math.sqrt(qe))


def _load_geoid() -> tuple[GeoidGrid | None, str]:
    from archytas.geoid import GeoidUnavailable, load_default

    try:
        g = load_default()
    except (GeoidUnavailable, ValueError, OSError) as exc:
        print(f"gps_receiver: WARNING: NAV-PVT hMSL = ellipsoid height: {exc}", file=sys.stderr,
              flush=True)
        return None, "unavailable"
    return g, f"EGM96 15' ({g.source})"


def cp_std_index(cp_sigma_cycles: float) -> int:
    """RXM-RAWX cpStdev index of a carrier sigma (cycles): 0.004 cycles * n, the smallest n >= 1
    whose value is not below the estimate, at most 15."""
    return int(min(15, max(1, math.ceil(cp_sigma_cycles / 0.004))))


def _reported_week(week: int, ep: ReceiverEpoch) -> int:
    """The week the receiver reports: off by the week_rollover fault's weeks; below 0 (an era
    before the first) it reports the raw 10-bit broadcast week."""
    w = week - ep.week_error
    return w if w >= 0 else week % 1024


class RoverUbxEncoder:
    """ReceiverEpoch -> the UBX frames of that epoch (pure; no bus)."""

    def __init__(self, receiver: Receiver, geoid: GeoidGrid | None = None):
        """``geoid`` None: hMSL carries the ellipsoid height (no grid on this machine)."""
        self.rx = receiver
        self.geoid = geoid
        p = receiver.profile
        self._pr_std = _std_index_pow2(p.code_sigma_m, 0.01)
        self._cp_std = int(min(15, max(1, math.ceil(p.carrier_sigma_m / 0.1903 / 0.004))))
        self._do_std = _std_index_pow2(p.doppler_sigma_hz, 0.002)
        sa = p.sa_sigma_m if p.sa_on else 0.0
        self.uere_m = math.sqrt(p.code_sigma_m**2 + sa**2 + 1.0)
        self._uere_sa_m = math.sqrt(p.code_sigma_m**2 + p.sa_sigma_m**2 + 1.0)
        self._uere_nosa_m = math.sqrt(p.code_sigma_m**2 + 1.0)
        self._last_hui: float | None = None
        self._t_prev: float | None = None  # the previous epoch (subframes completed since)
        self._tracked_since: dict[int, float] = {}  # PRN -> first epoch of its current lock
        self._chn: dict[int, int] = {}  # PRN -> tracking channel (RXM-SFRBX chn)
        self._t_start: float | None = None  # the first epoch: NAV-STATUS msss counts from it
        self._ttff_ms: int | None = None

    def frames(self, ep: ReceiverEpoch) -> list[bytes]:
        out = []
        # the accuracy the receiver reports follows SA as it is (sa_toggle switches it)
        self.uere_m = self._uere_sa_m if ep.sa_on else self._uere_nosa_m
        t = ep.t_gps_s
        utc = GPSTime.from_seconds(t).to_utc()
        leap = gps_utc_leap_s(utc)  # from the broadcast UTC parameters: right whatever the week
        if ep.leap_step_s:  # leap_second: GPS - UTC steps, UTC with it
            leap += ep.leap_step_s
            utc = utc - timedelta(seconds=ep.leap_step_s)
        if ep.week_error:  # week_rollover: the date it reports is off by whole weeks
            utc = utc - timedelta(weeks=ep.week_error)
        if self._last_hui is None or t - self._last_hui >= AID_HUI_PERIOD_S - 1e-6:
            self._last_hui = t
            out.append(ubx.encode_aid_hui(self._iono_utc(t, leap)))
        meas = tuple(
            ubx.RawxMeasurement(
                gnss_id=ubx.GNSS_ID_GPS, sv_id=m.prn, pr_m=m.pr_m, cp_cycles=m.cp_cycles,
                do_hz=m.do_hz, cno_dbhz=int(round(m.cno_dbhz)),
                locktime_ms=min(m.locktime_ms, 64500), pr_valid=True, cp_valid=m.cp_valid,
                half_cyc=m.half_cyc, sub_half_cyc=m.sub_half_cyc,
                pr_std_idx=pr_std_index(m.pr_sigma_m) if math.isfinite(m.pr_sigma_m) else self._pr_std,
                cp_std_idx=(cp_std_index(m.cp_sigma_cycles) if math.isfinite(m.cp_sigma_cycles)
                            else self._cp_std),
                do_std_idx=self._do_std)
            for m in ep.meas)
        out.append(ubx.encode_rawx(ubx.RawxEpoch(ep.rcv_tow_s, _reported_week(ep.week, ep), leap,
                                                 ep.clk_reset, meas)))
        out.extend(self._subframes(ep, t, leap))
        itow = int(round((t % 604_800.0) * 1000.0))
        f = ep.fix
        if f.valid:
            out.append(ubx.encode_nav_clock(ubx.NavClock(
                itow, int(round(f.clock_bias_m / C_MPS * 1e9)),
                int(round(f.clock_drift_mps / C_MPS * 1e9)),
                int(min(round(ep.dop.tdop * self.uere_m / C_MPS * 1e9), 2**32 - 1)), 1000)))
        used = set(f.residuals_m) if f.valid else set()
        svs = tuple(
            ubx.NavSatSv(
                gnss_id=0, sv_id=m.prn, cno_dbhz=int(round(m.cno_dbhz)),
                elev_deg=int(round(math.degrees(m.elevation_rad))),
                azim_deg=int(round(math.degrees(m.azimuth_rad))) % 360,
                pr_res_m=f.residuals_m.get(m.prn, 0.0) if f.valid else 0.0,
                quality_ind=7 if m.half_cyc else 4, sv_used=m.prn in used, health=1,
                diff_corr=False)
            for m in ep.meas)
        out.append(ubx.encode_nav_sat(ubx.NavSat(itow, svs)))
        out.append(ubx.encode_nav_timegps(self._timegps(ep, t, itow, leap)))
        out.append(ubx.encode_nav_dop(self._dop(ep, itow)))
        out.append(ubx.encode_nav_status(self._status(ep, t, itow)))
        out.append(ubx.encode_nav_velned(self._velned(ep, itow)))
        out.append(ubx.encode_nav_pvt(self._pvt(ep, itow, utc)))
        return out

    def _iono_utc(self, t: float, leap: int) -> ubx.IonoUtc:
        """The broadcast ionosphere and UTC parameters (AID-HUI, subframe 4 page 18)."""
        c = self.rx.profile.iono_coeffs
        g = GPSTime.from_seconds(t)
        return ubx.IonoUtc(alpha=c.alpha, beta=c.beta, leap_s=leap,
                           utc_tow_s=int(g.tow_s) // 4096 * 4096, utc_wnt=g.week % 256,
                           utc_wnf=g.week % 256, utc_dn=1, utc_lsf=leap)

    def _subframes(self, ep: ReceiverEpoch, t: float, leap: int) -> list[bytes]:
        """RXM-SFRBX for every LNAV subframe completed since the previous epoch (boundaries at
        GPS time multiples of 6 s in (t_prev, t]) by every satellite tracked now and
        continuously since that subframe's start: subframes 1-3 (the ephemeris broadcast at the
        frame's start, as ``broadcast_ephemeris``: what the station re-broadcasts as 1019) and
        subframe 4 when its page is 18 (ionosphere, UTC); the other pages of subframes 4 and 5
        (almanac, health) are not encoded.  Consumes no randomness."""
        prns = [m.prn for m in ep.meas]
        for k in [k for k in self._tracked_since if k not in prns]:
            del self._tracked_since[k]
            self._chn.pop(k, None)
        for k in prns:
            self._tracked_since.setdefault(k, t)
            if k not in self._chn:
                used = set(self._chn.values())
                self._chn[k] = next(c for c in range(256) if c not in used)
        t_prev, self._t_prev = self._t_prev, t
        if t_prev is None:
            return []
        out: list[bytes] = []
        b = (math.floor((t_prev + 1e-6) / 6.0) + 1) * 6.0
        while b <= t + 1e-6:
            sf_id, page, count = ubx.lnav_schedule(b)
            if sf_id <= 3 or page == ubx.LNAV_IONO_UTC_PAGE and sf_id == 4:
                start = b - 6.0
                frame_start = start - 6.0 * (sf_id - 1)
                week = int(start // 604_800.0)
                hui = self._iono_utc(start, leap) if sf_id == 4 else None
                for k in prns:
                    if self._tracked_since[k] > start + 1e-6:
                        continue  # not tracked from the subframe's start
                    eph = self.rx.broadcast_ephemeris(k, frame_start) if sf_id <= 3 else None
                    data = ubx.lnav_subframe_data(sf_id, count, week, eph, hui)
                    out.append(ubx.encode_rxm_sfrbx(k, ubx.lnav_sfrbx_dwrds(data),
                                                    chn=self._chn[k]))
            b += 6.0
        return out

    def _status(self, ep: ReceiverEpoch, t: float, itow: int) -> ubx.NavStatus:
        if self._t_start is None:
            self._t_start = t
        msss = int(round((t - self._t_start) * 1000.0))
        valid = ep.fix.valid
        if valid and self._ttff_ms is None:
            self._ttff_ms = msss
        return ubx.NavStatus(itow_ms=itow, gps_fix=3 if valid else 0, gps_fix_ok=valid,
                             diff_soln=False, wkn_set=valid, tow_set=valid,
                             ttff_ms=self._ttff_ms or 0, msss_ms=msss)

    def _velned(self, ep: ReceiverEpoch, itow: int) -> ubx.NavVelNed:
        f = ep.fix
        if not f.valid:
            return ubx.NavVelNed(itow, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 180.0)
        v = ecef_to_enu_matrix(f.lat_rad, f.lon_rad) @ f.vel_ecef_mps
        gs = float(np.hypot(v[0], v[1]))
        return ubx.NavVelNed(itow_ms=itow, vel_n_mps=float(v[1]), vel_e_mps=float(v[0]),
                             vel_d_mps=float(-v[2]), speed_mps=float(np.linalg.norm(v)),
                             g_speed_mps=gs, heading_deg=math.degrees(math.atan2(v[0], v[1]))
                             % 360.0, s_acc_mps=0.1 * ep.dop.pdop,
                             c_acc_deg=180.0 if gs < 1 else 5.0)

    def _timegps(self, ep: ReceiverEpoch, t: float, itow: int, leap: int) -> ubx.NavTimeGps:
        tow = t % 604_800.0
        ftow = int(round((tow - itow / 1000.0) * 1e9))
        valid = ep.fix.valid
        t_acc = (int(min(ep.dop.tdop * self.uere_m / C_MPS * 1e9, 2**32 - 1))
                 if valid and math.isfinite(ep.dop.tdop) else 2**32 - 1)
        return ubx.NavTimeGps(itow_ms=itow, ftow_ns=max(-500_000, min(ftow, 500_000)),
                              week=_reported_week(int(t // 604_800.0), ep), leap_s=leap,
                              t_acc_ns=t_acc,
                              tow_valid=valid, week_valid=valid, leap_s_valid=True)

    def _dop(self, ep: ReceiverEpoch, itow: int) -> ubx.NavDop:
        g, p, t, v, h, n, e = dops_enu([m.elevation_rad for m in ep.meas],
                                       [m.azimuth_rad for m in ep.meas])
        return ubx.NavDop(itow, g, p, t, v, h, n, e)

    def hmsl_m(self, alt_m: float, lat_rad: float, lon_rad: float) -> float:
        if self.geoid is None:
            return alt_m
        return self.geoid.msl_height_m(alt_m, math.degrees(lat_rad), math.degrees(lon_rad))

    def _pvt(self, ep: ReceiverEpoch, itow: int, utc) -> ubx.NavPvt:
        f = ep.fix
        sec_f = utc.second + utc.microsecond * 1e-6
        sec = int(round(sec_f))
        nano = int(round((sec_f - sec) * 1e9))
        if sec == 60:  # rounding up to the next minute: keep it simple and stay in range
            sec, nano = 59, nano + 1_000_000_000
        if not f.valid:
            return ubx.NavPvt(itow, utc.year, utc.month, utc.day, utc.hour, utc.minute, sec, nano,
                              True, True, True, 1_000_000, 0, False, False, f.n_used, 0.0, 0.0,
                              0.0, 0.0, 1e6, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 180.0,
                              99.99)
        v_enu = ecef_to_enu_matrix(f.lat_rad, f.lon_rad) @ f.vel_ecef_mps
        gs = float(np.hypot(v_enu[0], v_enu[1]))
        head = math.degrees(math.atan2(v_enu[0], v_enu[1])) % 360.0
        d = ep.dop
        return ubx.NavPvt(
            itow_ms=itow, year=utc.year, month=utc.month, day=utc.day, hour=utc.hour,
            minute=utc.minute, second=sec, nano_ns=nano, valid_date=True, valid_time=True,
            fully_resolved=True,
            t_acc_ns=int(min(d.tdop * self.uere_m / C_MPS * 1e9, 2**32 - 1)),
            fix_type=3, gnss_fix_ok=True, diff_soln=False, num_sv=f.n_used,
            lon_deg=math.degrees(f.lon_rad), lat_deg=math.degrees(f.lat_rad), height_m=f.alt_m,
            hmsl_m=self.hmsl_m(f.alt_m, f.lat_rad, f.lon_rad), h_acc_m=d.hdop * self.uere_m, v_acc_m=d.vdop * self.uere_m,
            vel_n_mps=float(v_enu[1]), vel_e_mps=float(v_enu[0]), vel_d_mps=float(-v_enu[2]),
            g_speed_mps=gs, head_mot_deg=head, s_acc_mps=0.1 * d.pdop, head_acc_deg=180.0 if gs < 1 else 5.0,
            p_dop=d.pdop)


class RoverEmulator:
    """The rover receiver as a truth-driven object (no bus): ``on_truth(ts)`` for every truth
    sample, UBX frames go to ``publisher.put(bytes)`` through the fault link; testable with a
    fake truth feed and a list publisher.  ``board``: the node's FaultBoard (default: the
    scenario timeline only)."""

    def __init__(self, scenario, publisher, board: FaultBoard | None = None) -> None:
        from archytas.node_loop import EpochScheduler

        self.scenario = sc = scenario
        self.board = board if board is not None else FaultBoard("gps_receiver", sc, None)
        self.rx = Receiver.from_scenario("rover", sc)
        self.rx.attach_faults(self.board, rng_for(sc, "gps_receiver", "gnss_faults"))
        self.geoid, self.geoid_model = _load_geoid()
        self.enc = RoverUbxEncoder(self.rx, self.geoid)
        self.sched = EpochScheduler(sc.gnss.rate_hz)
        self.pub = FaultyPublisher(publisher, self.board, rng_for(sc, "gps_receiver", "ubx_link"),
                                   targets=("gps_receiver",))
        self.counts: Counter[str] = Counter()
        self.n_view: list[int] = []
        self.pdops: list[float] = []
        self.epochs = 0
        self.stuck_epochs = 0

    def on_truth(self, ts) -> None:
        from archytas.node_loop import antenna_at, truth_gps_s

        self.pub.tick(ts.t_s)  # release delayed frames at truth resolution
        for t in self.sched.due(truth_gps_s(ts)):
            a = antenna_at(ts, t)
            ep = self.rx.epoch(t, a.pos_ecef_m, a.vel_ecef_mps, a.lat_rad, a.lon_rad, a.alt_m,
                               attitude_rad=a.attitude_rad)
            t_s = self.board.sim_s(t)
            for fr in self.enc.frames(ep):
                self.pub.put(fr, t_s)
                self.counts[ubx.message_name(fr) or "?"] += 1
            self.epochs += 1
            self.stuck_epochs += ep.stuck
            self.n_view.append(ep.n_in_view)
            if math.isfinite(ep.dop.pdop):
                self.pdops.append(ep.dop.pdop)

    def finish(self) -> None:
        self.pub.flush()

    def report(self) -> dict:
        sc = self.scenario
        out = {
            "epochs": self.epochs,
            "frames_produced": sum(self.counts.values()),
            "frames_published": self.pub.stats["sent"],
            "frames_by_type": dict(self.counts),
            "sats_in_view_min": min(self.n_view) if self.n_view else 0,
            "sats_in_view_max": max(self.n_view) if self.n_view else 0,
            "mean_pdop": float(np.mean(self.pdops)) if self.pdops else None,
            "clock_resets": self.rx.clock_resets,
            "cycle_slips": self.rx.slips,
            "cycle_slips_by_kind": dict(self.rx.slips_by_kind),
            "cycle_slips_injected": self.rx.slips_injected,
            "jamming_lock_losses": self.rx.jam_lock_losses,
            "profile": sc.gnss.profile,
            "rate_hz": sc.gnss.rate_hz,
            "link": dict(self.pub.stats),
            "fault_stuck_epochs": self.stuck_epochs,
            "geoid": self.geoid_model,
        }
        out.update(self.rx.faults.report() if self.rx.faults is not None else {})
        out.update(self.board.report())
        return out


def main(ctx) -> int:
    from archytas.bus.zenoh_bus import open_client, reliable_publisher
    from archytas.node_loop import SilentUntilResume, run_truth_loop

    sc = ctx.scenario
    session = open_client(ctx.zenoh_endpoint)
    raw_pub = reliable_publisher(session, keys.ROVER_UBX)
    board = FaultBoard("gps_receiver", sc, session)
    emu = RoverEmulator(sc, raw_pub, board)
    print(f"gps_receiver: profile {sc.gnss.profile}, {sc.gnss.rate_hz} Hz, "
          f"constellation {sc.gnss.constellation}, {len(board.scheduled())} fault(s) in the timeline",
          flush=True)

    # restarted by the launcher (process_kill): silent until it comes back (acked meanwhile)
    resume = SilentUntilResume(emu.on_truth)

    try:
        stats = run_truth_loop(session, "gps_receiver", ctx.lockstep, resume)
        emu.finish()
    finally:
        board.close()
        raw_pub.undeclare()
        session.close()
    report = emu.report()
    report.update({f"loop_{k}": v for k, v in stats.items()})
    if resume.report() is not None:
        report["restart"] = resume.report()
    ctx.write_report(report)
    print(f"gps_receiver: {emu.epochs} epochs, {emu.pub.stats['sent']} frames sent", flush=True)
    return 0
