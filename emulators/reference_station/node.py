"""Reference-station node: ``python -m emulators.reference_station``.

The same ``Receiver`` in the "reference" role at ``scenario.reference_station`` (surveyed,
stationary), independent noise and clock, common errors shared with the rover through the
scenario seed.  Truth is used only as the clock.  Publishes RTCM 3 frames on ``keys.BASE_RTCM3``,
one frame per sample: 1005 on the first epoch and every 10 s; 1019 for every satellite above the
horizon when its ephemeris is new or changes (IODE/toe) and again every 10 s (with the 1005, so a
restarted rover warm-starts from the wires within 10 s; stations often use 30-60 s); 1004 every epoch
(at ``scenario.gnss.rate_hz``), after the 1005/1019 of that epoch.

Time tags: the station measures at whole epochs of its *own* clock, as a receiver does (u-blox
RXM-RAWX rcvTow; RTCM 10403.3 DF004 "GPS Epoch Time" is the receiver's measurement time, 1 ms
resolution).  The epoch tagged T is measured at true GPS time T - b, b the station clock offset
(kept within +-0.5 ms by its millisecond jumps), so the offset implied by the pseudoranges
(PR + c dt_sv - range, over c) equals tag - true time and a nav computer that places the
satellites at tag - b (RTKLIB's transmit-time rule) places them right.  Stamping T on
measurements taken at T would misplace every correction by range rate x b (0.2 m at b = 0.3 ms).

Message sets (``[reference_station] observations``, env ``ARCHYTAS_BASE_OBSERVATIONS``):
"1004" (default) sends 1005 + 1019 + 1004; "msm4" / "msm7" send 1006 (the ARP with its height
above the marker, ``ANTENNA_HEIGHT_M``) + 1033 (antenna and receiver descriptors) every 10 s,
1019 as above and 1074 / 1077 every epoch.  The carrier phase: a 1004 has no half-cycle
indicator, so a phase whose half-cycle ambiguity is not yet resolved (RXM-RAWX halfCyc clear in
the rover's terms) is sent as invalid (DF012 = 0x80000), as a receiver that cannot flag it must;
an MSM sends it with DF420 set.  MSM lock times are the receiver's own (DF402 / DF407 from the
lock time in ms), MSM7's phaserange rate is -wavelength x Doppler.

Latency: frames leave ``scenario.gnss.correction_latency_s`` (default 1 s) after their epoch --
the station's processing plus the datalink (RTCA DO-253 budgets GBAS message latency in
fractions of a second; RTCM over NTRIP/radio is typically 1-2 s), so corrections have an age.

Faults (docs/faults.md): ``StationEmulator`` owns a ``FaultBoard("reference_station")``;
signal faults act inside the receiver (``Receiver.attach_faults``), ``bad_ephemeris`` on the
1019 it re-broadcasts (a new IODE at fault start and end, so it is sent at once),
``wrong_station_position`` on the ARP of the 1005 (sent at once when the announced ARP changes),
and the link faults (off, garbage, slow, delayed, intermittent, corrections_stale /
_delayed / _corrupt, partition) in the ``FaultyPublisher`` around the RTCM publisher.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from archytas.contracts import keys, rtcm3
from archytas.faults import FaultBoard, rng_for
from archytas.faults.zenoh_link import FaultyPublisher
from archytas.frames import ecef_to_enu_matrix
from archytas.gnss.ephemeris import L1_WAVELENGTH_M, sat_pos_vel
from archytas.gnss.receiver import Receiver, ReceiverEpoch, station_ecef

STATION_ID = 1
ANTENNA_HEIGHT_M = 1.8  # DF028: the ARP (the scenario's position) 1.8 m above the survey marker
# 1033: the IGS name of an antenna without a calibrated phase-centre model (the emulation has no
# phase-centre offsets or variations), and the emulator as the receiver
ANTENNA_DESCRIPTOR = "ADVNULLANTENNA  NONE"
RECEIVER_DESCRIPTOR = "ARCHYTAS GPS L1 EMULATOR"
FIRMWARE = "archytas-gnss 1"
MSM_TYPES = {"msm4": 1074, "msm7": 1077}
PERIOD_1005_S = 10.0
PERIOD_1019_S = 10.0  # with each 1005: a (re)started nav computer has ephemerides within 10 s


class BaseRtcmEncoder:
    """ReceiverEpoch -> the RTCM 3 frames of that epoch (pure; no bus)."""

    def __init__(self, receiver: Receiver, site, station_id: int = STATION_ID,
                 observations: str | None = None):
        """``observations``: "1004", "msm4" or "msm7" (default: the site's ``observations``,
        else "1004")."""
        self.rx = receiver
        self.site = site
        self.station_id = station_id
        obs = observations if observations is not None else getattr(site, "observations", "1004")
        if obs != "1004" and obs not in MSM_TYPES:
            raise ValueError(f"observations = {obs!r}; allowed: 1004, {', '.join(MSM_TYPES)}")
        self.observations = obs
        self.sent_1033 = 0
        self.arp_ecef_m = station_ecef(site.lat_deg, site.lon_deg, site.alt_m)
        self._r_enu = ecef_to_enu_matrix(math.radians(site.lat_deg), math.radians(site.lon_deg))
        self._last_1005: float | None = None
        self._last_arp: np.ndarray | None = None
        self._eph_sent: dict[int, tuple[tuple, float]] = {}
        self.sent_1005 = 0
        self.sent_1019 = 0

    def announced_arp_ecef_m(self, t: float) -> np.ndarray:
        """The ARP the 1005 carries at t: the surveyed one, or displaced by a
        wrong_station_position fault (the measurements stay from the surveyed one)."""
        if self.rx.faults is None:
            return self.arp_ecef_m
        return self.arp_ecef_m + self.rx.faults.station_offset_ecef_m(
            t, math.radians(self.site.lat_deg), math.radians(self.site.lon_deg))

    def prns_above_horizon(self, t: float) -> list[int]:
        es = self.rx.constellation.truth_set(t)
        pos, _, _ = sat_pos_vel(es, t, with_velocity=False)
        up = (pos - self.arp_ecef_m) @ self._r_enu.T
        return [int(k) for k, u in zip(es.prn, up, strict=False) if u[2] > 0.0]

    def frames(self, ep: ReceiverEpoch) -> list[bytes]:
        t = ep.t_gps_s
        out = []
        arp = self.announced_arp_ecef_m(t)
        changed = self._last_arp is not None and not np.array_equal(arp, self._last_arp)
        if self._last_1005 is None or changed or t - self._last_1005 >= PERIOD_1005_S - 1e-6:
            self._last_1005 = t
            self._last_arp = arp
            xyz = (float(arp[0]), float(arp[1]), float(arp[2]))
            if self.observations == "1004":
                out.append(rtcm3.encode_1005(rtcm3.StationPosition(self.station_id, xyz)))
            else:
                out.append(rtcm3.encode_1006(rtcm3.StationPosition(
                    self.station_id, xyz, antenna_height_m=ANTENNA_HEIGHT_M)))
                out.append(rtcm3.encode_1033(rtcm3.StationDescriptor(
                    self.station_id, ANTENNA_DESCRIPTOR, 0, "", RECEIVER_DESCRIPTOR, FIRMWARE,
                    f"{self.station_id:04d}")))
                self.sent_1033 += 1
            self.sent_1005 += 1
        for prn in self.prns_above_horizon(t):
            eph = self.rx.broadcast_ephemeris(prn, t)
            ident = (eph.iode, eph.toe_s, eph.week, eph.m0_rad, eph.sqrt_a_sqrtm, eph.i0_rad)
            prev = self._eph_sent.get(prn)
            if prev is None or prev[0] != ident or t - prev[1] >= PERIOD_1019_S - 1e-6:
                self._eph_sent[prn] = (ident, t)
                out.append(rtcm3.encode_1019(eph))
                self.sent_1019 += 1
        tow = round((ep.rcv_tow_s % 604_800.0) * 1000.0) / 1000.0  # the station clock's reading
        if self.observations == "1004":
            # 1004 cannot flag an open half cycle (a profile without the half-cycle model has
            # none: its phase goes out from the first epoch, as the seed's did)
            open_half = self.rx.profile.half_cycle_model
            sats = tuple(
                rtcm3.RtcmSatObs(m.prn, m.pr_m,
                                 m.cp_cycles * L1_WAVELENGTH_M
                                 if m.cp_valid and (m.half_cyc or not open_half) else None,
                                 rtcm3.lock_indicator(m.locktime_ms / 1000.0), m.cno_dbhz,
                                 lock_time_s=m.locktime_ms / 1000.0)
                for m in ep.meas[:31])
            out.append(rtcm3.encode_1004(rtcm3.RtcmObservations(self.station_id, tow, sats)))
            return out
        msg_type = MSM_TYPES[self.observations]
        sats = tuple(
            rtcm3.RtcmSatObs(m.prn, m.pr_m, m.cp_cycles * L1_WAVELENGTH_M if m.cp_valid else None,
                             0, m.cno_dbhz, half_cycle=not m.half_cyc,
                             lock_time_s=m.locktime_ms / 1000.0,
                             phaserange_rate_mps=-m.do_hz * L1_WAVELENGTH_M)
            for m in ep.meas[:31])
        out.append(rtcm3.encode_msm(rtcm3.RtcmObservations(self.station_id, tow, sats,
                                                           msg_type=msg_type), msg_type))
        return out


class StationEmulator:
    """The reference station as a truth-driven object (no bus): ``on_truth(ts)`` for every truth
    sample, frames go to ``publisher.put(bytes)`` through the fault link; testable with a fake
    truth feed and a list publisher.  ``board``: the node's FaultBoard (default: the scenario
    timeline only)."""

    def __init__(self, scenario, publisher, board: FaultBoard | None = None) -> None:
        from archytas.node_loop import EpochScheduler

        self.scenario = sc = scenario
        self.site = site = sc.reference_station
        self.board = board if board is not None else FaultBoard("reference_station", sc, None)
        self.rx = Receiver.from_scenario("reference", sc)
        self.rx.attach_faults(self.board, rng_for(sc, "reference_station", "gnss_faults"))
        self.enc = BaseRtcmEncoder(self.rx, site)
        self.pos = self.enc.arp_ecef_m
        self.lat, self.lon = math.radians(site.lat_deg), math.radians(site.lon_deg)
        self.sched = EpochScheduler(sc.gnss.rate_hz)
        self.pub = FaultyPublisher(publisher, self.board, rng_for(sc, "reference_station", "rtcm_link"),
                                   targets=("reference_station", "dgps_link"),
                                   latency_s=sc.gnss.correction_latency_s)
        self.counts: Counter[int] = Counter()
        self.n_view: list[int] = []
        self.pdops: list[float] = []
        self.epochs = 0
        self.in_flight_at_end = 0

    def on_truth(self, ts) -> None:
        from archytas.node_loop import truth_gps_s

        self.pub.tick(ts.t_s)  # release delayed frames at truth resolution
        for t in self.sched.due(truth_gps_s(ts)):
            # the epoch tagged t on the station clock is measured at true time t - b (module doc)
            t_true = t - self.predicted_clock_offset_s(t)
            ep = self.rx.epoch(t_true, self.pos, (0.0, 0.0, 0.0), self.lat, self.lon,
                               self.site.alt_m)
            t_s = self.board.sim_s(t)
            for fr in self.enc.frames(ep):
                self.pub.put(fr, t_s)
                self.counts[rtcm3.message_type(fr) or 0] += 1
            self.epochs += 1
            self.n_view.append(ep.n_in_view)
            if math.isfinite(ep.dop.pdop):
                self.pdops.append(ep.dop.pdop)

    def predicted_clock_offset_s(self, t_gps_s: float) -> float:
        """The station clock's offset from GPS time at t: its bias carried by its drift from the
        last epoch, wrapped into +-0.5 ms as the receiver's millisecond jumps keep it (the clock's
        random walk over one epoch, ~1e-10 s, is the only part not predicted)."""
        rx = self.rx
        last = rx._last_t
        b = rx.clock.bias_s + (0.0 if last is None else rx.clock.drift * (t_gps_s - last))
        b -= rx.ms_jumps * 1e-3
        if rx.profile.ms_clock_jumps:
            b -= 1e-3 * round(b / 1e-3) if abs(b) > 0.5e-3 else 0.0
        return b

    def finish(self) -> None:
        """End of the run: frames still in the datalink (its latency, a delay fault) never
        arrived anywhere -- counted as in flight, not sent after the receivers have stopped."""
        self.in_flight_at_end = self.pub.held

    def report(self) -> dict:
        out = {
            "epochs": self.epochs,
            "frames_produced": sum(self.counts.values()),
            "frames_published": self.pub.stats["sent"],
            "frames_by_type": {str(k): v for k, v in self.counts.items()},
            "sats_in_view_min": min(self.n_view) if self.n_view else 0,
            "sats_in_view_max": max(self.n_view) if self.n_view else 0,
            "mean_pdop": float(np.mean(self.pdops)) if self.pdops else None,
            "clock_resets": self.rx.clock_resets,
            "jamming_lock_losses": self.rx.jam_lock_losses,
            "station_id": self.enc.station_id,
            "observations": self.enc.observations,
            "arp_ecef_m": [float(v) for v in self.pos],
            "link": dict(self.pub.stats),
            "frames_in_flight_at_end": self.in_flight_at_end,
        }
        out.update(self.rx.faults.report() if self.rx.faults is not None else {})
        out.update(self.board.report())
        return out


def main(ctx) -> int:
    from archytas.bus.zenoh_bus import open_client, reliable_publisher
    from archytas.node_loop import SilentUntilResume, run_truth_loop

    sc = ctx.scenario
    site = sc.reference_station
    session = open_client(ctx.zenoh_endpoint)
    raw_pub = reliable_publisher(session, keys.BASE_RTCM3)
    board = FaultBoard("reference_station", sc, session)
    emu = StationEmulator(sc, raw_pub, board)
    print(f"reference_station: {site.name}, profile {sc.gnss.profile}, {sc.gnss.rate_hz} Hz, "
          f"{len(board.scheduled())} fault(s) in the timeline", flush=True)

    # restarted by the launcher (process_kill): silent until it comes back (acked meanwhile)
    resume = SilentUntilResume(emu.on_truth)

    try:
        stats = run_truth_loop(session, "reference_station", ctx.lockstep, resume)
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
    print(f"reference_station: {emu.epochs} epochs, {emu.pub.stats['sent']} frames sent", flush=True)
    return 0
