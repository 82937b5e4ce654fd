"""The navigation computer without a bus: wires in (CAN, UBX, RTCM 3), MAVLink and run-folder
CSVs out.  The live process (``live.py``) and ``replay`` both drive it:

    on_can(msg)        CAN frame  -> CanImuDriver  -> horizon ("imu"), then fusion up to H
    on_ubx(chunk)      UBX bytes  -> UbxDriver     -> horizon ("rover")
    on_rtcm(chunk)     RTCM bytes -> RtcmDriver    -> horizon ("base", at epoch + base latency)
    on_clock(gps_s)    the bench clock without an IMU sample (watchdog, MAVLink rates)
    finish()           drain the horizon to the last IMU sample, flush the CSVs

Fusion at the horizon (``horizon.py`` gives the order): an IMU sample -> ``ImuPropagation``
(plausibility, split steps, gaps) -> ``estimator.predict``; base items -> ``DgpsCorrector``; a
rover RXM-RAWX -> ``DgpsCorrector.correct`` -> (``HatchBank.smooth`` when
``use_carrier_smoothing``: carrier-smoothed pseudoranges, a filter restarted on the receiver's
slip evidence) -> ``estimator.fuse_gnss``.  Output: the estimator's solution at the horizon,
every ``1/output_rate_hz`` of sim time, into ``nav_<tag>.csv`` (from the first solution not
flagged ``initialising``); every innovation record into ``innovations_<tag>.csv``; the solution
predicted to the newest IMU sample (``OutputPredictor``) to MAVLink -- sent *before* the fusion
at the horizon that the same sample releases, so a GNSS epoch's fusion never delays it.

Parameters (MAVLink PARAM_SET, ``params.py``): the node's own take effect at once; an
``EstimatorConfig`` field reaches the estimator through ``set_config``.

Integrity (``nav_computer.integrity``): at every fused epoch the snapshot protection levels of
the satellites the estimator fused; on the output grid the filter levels of the solution's
covariance; the larger of the two is judged against the alert limits of ``[nav] operation``.  A
level over its limit: STATUSTEXT "integrity alarm" once per transition, the flag ``hpl_alarm`` /
``vpl_alarm`` in the nav csv (ESTIMATOR_STATUS stays the estimator's health); the levels on
MAVLink (NAMED_VALUE_FLOAT ``HPL`` / ``VPL``) and in the csv.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from archytas.contracts.rtcm3 import RtcmObservations
from archytas.contracts.ubx import IonoUtc, NavPvt, RawxEpoch
from archytas.frames import geodetic_to_ecef, local_gravity_mps2
from archytas.scenario import Scenario
from nav_computer import report as nav_report
from nav_computer.bias_watch import BiasWatch
from nav_computer.carrier import ReceiverSlips
from nav_computer.dgps import DgpsCorrector, broadcast_atmosphere
from nav_computer.drivers.can_imu import CanImuDriver
from nav_computer.drivers.rtcm import RtcmDriver
from nav_computer.drivers.ubx import UbxDriver, week_off
from nav_computer.estimators import EstimatorConfig, HatchBank, make_estimator
from nav_computer.estimators.checks import StuckDetector, chi2_threshold
from nav_computer.estimators.checks.imu import ImuChecks
from nav_computer.fault_commands import FaultCommandBridge
from nav_computer.horizon import FusionHorizon, OutputPredictor
from nav_computer.integrity import (
    IntegrityAlarm,
    IntegrityMonitor,
    ProtectionLevels,
    alert_limits,
    p_bias,
    snapshot_for_epoch,
)
from nav_computer.mavlink_out import MavlinkOut, NavStatus
from nav_computer.modes import (
    SEVERITY_INFO,
    SEVERITY_NOTICE,
    SEVERITY_WARNING,
    EventLog,
    ModeMachine,
)
from nav_computer.output import NavOutputFiles, TangentPlane
from nav_computer.params import NavParams, ParamStore
from nav_computer.propagation import ImuPropagation
from nav_computer.status import gps_raw, nav_status
from nav_computer.tuning import default_params, imu_check_config
from nav_computer.types import Estimator, ImuSample, InnovationRecord, NavSolution
from nav_computer.watchdog import GNSS_LOST_EPOCHS, WireWatchdog


class NavComputer:
    """Everything between the wires and the outputs, deterministic in measurement time."""

    def __init__(self, scenario: Scenario, estimator_name: str, out_dir: Path,
                 mavlink_endpoints: list[str] | None = None,
                 estimator: Estimator | None = None,
                 nav_params: NavParams | None = None,
                 est_config: EstimatorConfig | None = None,
                 event_sink: Callable[[dict], None] | None = None, tag: str | None = None,
                 signing_key: bytes | None = None,
                 fault_sink: Callable[[bytes], None] | None = None, restart: int = 0,
                 mavlink_allow_unsigned: bool = False):
        self.sc = scenario
        # a restarted process (the launcher's process_kill, env ARCHYTAS_RESTART = N >= 1) appends
        # to the CSVs of the run and warm-starts from the wires alone: its state is not the
        # killed one's, so the run is not reproducible by a replay of the wires
        self.restart = int(restart)
        self.name = estimator_name
        self.tag = tag or estimator_name  # names the outputs: nav_<tag>.csv, innovations_<tag>.csv
        self.start_gps_s = scenario.time.start_gps.seconds
        o = scenario.origin
        self.plane = TangentPlane(o.lat_rad, o.lon_rad, o.alt_m)
        nav0, est0 = default_params(scenario)
        self.params = ParamStore(nav_params or nav0, est_config or est0)
        self.estimator: Estimator = estimator or make_estimator(
            estimator_name, self.params.est, o.lat_rad, o.lon_rad, o.alt_m)
        self.imu_drv = CanImuDriver(scenario.imu.rate_hz)
        # carrier smoothing (seed V.D first step) when EstimatorConfig.use_carrier_smoothing
        self.hatch = HatchBank(self.params.est.hatch_window)
        self.slips = ReceiverSlips()
        self.ubx_drv = UbxDriver(self.start_gps_s)
        self.rtcm_drv = RtcmDriver(self.start_gps_s)
        nav = self.params.nav
        cap_imu = int(math.ceil(scenario.imu.rate_hz * (nav.horizon_delay_s + 2.0)))
        self.horizon = FusionHorizon(nav.horizon_delay_s, {"imu": cap_imu})
        self.dgps = DgpsCorrector(
            max_age_s=nav.dgps_max_age_s, elev_mask_rad=math.radians(nav.elev_mask_deg),
            use_dgps=nav.use_dgps, atmosphere=broadcast_atmosphere(),
            dgps_sigma_m=nav.dgps_sigma_m, standalone_sigma_m=nav.standalone_sigma_m,
            ref_week=scenario.time.start_gps.week, rx_code_sigma_m=nav.rx_code_sigma_m,
            clock_s1_s=self.params.est.clock_s1_s, clock_s2_per_s=self.params.est.clock_s2_per_s)
        g = float(local_gravity_mps2(o.lat_rad, o.alt_m))
        self.predictor = OutputPredictor(np.array([0.0, 0.0, -g]))
        self.files = NavOutputFiles(Path(out_dir), self.tag, self.plane, append=self.restart > 0)
        self.log = EventLog(self.start_gps_s, event_sink)
        self.events = self.log.events
        self.modes = ModeMachine(self.log)
        self.mav: MavlinkOut | None = None
        if mavlink_endpoints:
            self.mav = MavlinkOut(list(mavlink_endpoints), self.params, self.plane,
                                  on_param_set=self._on_param_set,
                                  pos_rate_hz=max(25.0, min(nav.output_rate_hz, 50.0)),
                                  start_gps_s=self.start_gps_s, signing_key=signing_key,
                                  on_command=self._on_command,
                                  allow_unsigned=mavlink_allow_unsigned)
            self.log.statustext = self.mav.statustext
            self.rtcm_drv.on_frame = self._forward_rtcm
        self.base_pos_fallback = geodetic_to_ecef(
            scenario.reference_station.lat_rad, scenario.reference_station.lon_rad,
            scenario.reference_station.alt_m)
        # first-use costs paid now, not at the first epoch (a live node's latency): the chi-square
        # quantiles of RAIM / the consistency monitor import scipy.special (~0.15 s)
        chi2_threshold(1, self.params.est.raim_p_false_alarm)
        for dof in range(1, 13):  # the protection levels' p_bias for 5..16 satellites (~20 ms)
            p_bias(dof)
        limits = alert_limits(scenario.nav.operation)
        # a snapshot level holds until the rover wire would be judged lost
        self.integrity = IntegrityMonitor(limits, GNSS_LOST_EPOCHS / scenario.gnss.rate_hz)
        self.integrity_alarm = IntegrityAlarm(limits)
        self._pl: ProtectionLevels | None = None
        self.pl_rows: Counter[str] = Counter()  # output rows judged: rows, h_available, v_available
        # fusion state (owned by the one processing thread)
        self.fusion: Counter[str] = Counter()
        # IMU plausibility checks (estimators/checks/imu.py): judged on the newest sample,
        # applied at the fusion horizon (held values, spikes replaced, gaps spanned)
        self.imu_checks = ImuChecks(scenario.imu.rate_hz,
                                    imu_check_config(scenario.imu.grade, scenario.imu.rate_hz))
        self.prop = ImuPropagation(self.estimator, self.imu_checks, self.imu_drv.nominal_dt_s,
                                   self._peek_imu, self.fusion)
        self.bias_watch = BiasWatch(self.fusion, self.start_gps_s)
        self._out_slot: int | None = None
        self._last_pvt: NavPvt | None = None
        self._last_sol: NavSolution | None = None
        self._last_test_ratio = 0.0
        self.imu_cost_ns: list[int] = []
        self.wall0: float | None = None
        self.wall1: float | None = None
        self.t_first_imu: float | None = None
        self.param_changes: list[tuple[float, str, float]] = []
        # wire watchdog: sim-time timeouts of each wire, flagged on MAVLink
        self.watchdog = WireWatchdog(scenario.gnss.rate_hz)
        # the bench clock when the newest IMU sample arrived: "lost" = nothing arrives, "late" =
        # samples arrive but behind the clock (a delayed CAN link)
        self._imu_arrival_clock_s: float | None = None
        self._clock_gps_s: float | None = None  # the bench clock: newest of IMU / lockstep time
        # a zenoh partition of this node (``archytas.faults.zenoh_link.PartitionGate``; the live
        # node sets it): rover / base items inside the fault dropped by measurement time, counted
        self.partition: Any = None
        self.partition_dropped: Counter[str] = Counter()
        self.faults = FaultCommandBridge(fault_sink, self.log)
        self.fault_commands = self.faults.counts
        self._stuck_det = StuckDetector()  # frozen GNSS data (checks.StuckDetector)
        self._rawx_week_off = 0  # weeks the last RXM-RAWX's own week was off (drivers.ubx)
        self._leap_s: int | None = None  # GPS - UTC of the last RXM-RAWX
        self._last_rawx_s: float | None = None  # the tag of the last RXM-RAWX released

    @property
    def mode(self) -> str:
        return self.modes.mode

    def _peek_imu(self) -> ImuSample | None:
        nxt = self.horizon.peek("imu")
        return nxt.payload if nxt is not None else None

    # ------------------------------------------------------------------ wires in
    def on_can(self, msg) -> ImuSample | None:
        s = self.imu_drv.feed(msg)
        if s is not None:
            self.on_imu(s)
        elif self.horizon.newest_imu_s is not None:
            # a frame that completed no sample (another node's id, a babbler, a broken frame)
            # still carries the bench time: the IMU watchdog's clock when only such frames
            # arrive (a babbling node starving the IMU); deterministic, in the CAN log
            ts = getattr(msg, "timestamp", None)
            lost_after = self.watchdog.imu_lost_after_s
            if ts is not None and math.isfinite(ts) and ts > self.horizon.newest_imu_s + lost_after:
                self.on_clock(float(ts))
        return s

    def on_ubx(self, chunk: bytes, sent_after_s: float | None = None) -> None:
        """``sent_after_s``: lockstep, the rover's last ack before this chunk (GPS s; horizon
        rule 6)."""
        for t, m in self.ubx_drv.feed(chunk):
            self.push_rover(t, m, sent_after_s)

    def on_rtcm(self, chunk: bytes, sent_after_s: float | None = None) -> None:
        for t, m in self.rtcm_drv.feed(chunk):
            self.push_base(t, m, sent_after_s)

    def _forward_rtcm(self, frame: bytes) -> None:
        """A good RTCM 3 frame on to MAVLink as GPS_RTCM_DATA while NAV_RTCM_FWD is set."""
        if self.params.nav.rtcm_to_mavlink and self.mav is not None:
            self.mav.send_rtcm(frame)

    def _partitioned(self, kind: str, t_s: float) -> bool:
        gate = self.partition
        if gate is not None and gate.blocked(t_s - self.start_gps_s):
            self.partition_dropped[kind] += 1
            return True
        return False

    def push_rover(self, t_s: float, msg, sent_after_s: float | None = None) -> None:
        if self._partitioned("rover", t_s):
            return
        if isinstance(msg, RawxEpoch):
            self.watchdog.rover_epochs.push(t_s)
        self.horizon.push("rover", t_s, msg, sent_after_s)

    def push_base(self, t_s: float, msg, sent_after_s: float | None = None) -> None:
        if self._partitioned("base", t_s):
            return
        if isinstance(msg, RtcmObservations):
            self.watchdog.base_epochs.push(t_s)
        h = self.horizon
        if h.push("base", t_s + self.params.nav.base_latency_s, (t_s, msg, False), sent_after_s):
            return
        if sent_after_s is not None:
            # lockstep: counted late, and applied at the horizon at the bench time it was sent
            # (rule 6): the same place in the stream whatever this process's progress when it
            # arrived
            h.push("base", sent_after_s - h.delay_s, (t_s, msg, True))
            self.fusion["base_items_late_applied"] += 1
            return
        self._late_base(t_s, msg)

    def _late_base(self, t_s: float, msg) -> None:
        """A base item behind the fusion horizon (delayed corrections): still used
        (``DgpsCorrector.on_base_message``), counted as late."""
        self.fusion["base_items_late_applied"] += 1
        if self.dgps.on_base_message(msg, t_s, late=True):
            self.fusion["base_epochs"] += 1

    def set_sources_through(self, gps_s: float) -> None:
        """Lockstep: every GNSS source has published everything up to ``gps_s`` (horizon rule 6);
        releases what that makes ready."""
        h = self.horizon
        if h.through_s is None or gps_s > h.through_s:
            h.through_s = gps_s
            for item in h.iter_ready():
                self._release(item)

    def on_imu(self, s: ImuSample) -> None:
        c0 = time.perf_counter_ns()
        if self.wall0 is None:
            self.wall0 = time.perf_counter()
            self.t_first_imu = s.t_s
        if not self.horizon.push("imu", s.t_s, s):
            return
        self.predictor.on_newest_imu(s)
        self._clock_gps_s = s.t_s if self._clock_gps_s is None else max(self._clock_gps_s, s.t_s)
        self._imu_arrival_clock_s = self._clock_gps_s
        evs = self.imu_checks.on_newest(self.imu_drv.last_wire, s)
        for e in evs:
            self.log.emit(e.t_s, f"imu:{e.key}:{'on' if e.on else 'off'}", e.text,
                          SEVERITY_WARNING if e.on else SEVERITY_NOTICE)
        self._check_wires(s.t_s, s)
        if evs and self.mav is not None:
            self.mav.send_status_now(self.status)
        mav = self.mav
        if mav is not None:
            # output first (predicted from the last anchor), then the fusion at the horizon: a
            # GNSS epoch's fusion (~2 ms) never delays the MAVLink of the newest sample
            mav.tick(s.t_s - self.start_gps_s, self.predictor.output, self.status)
        for item in self.horizon.iter_ready():
            self._release(item)
        if mav is not None and self.imu_drv.samples % 10 == 0:
            self.poll_mavlink(s.t_s)
        self.imu_cost_ns.append(time.perf_counter_ns() - c0)

    # ------------------------------------------------------------------ fusion at the horizon
    def _release(self, item) -> None:
        if item.wire == "imu":
            self._predict(item.payload)
        elif item.wire == "base":
            t_meas, m, late = item.payload
            if self.dgps.on_base_message(m, t_meas, late=late):
                self.fusion["base_epochs"] += 1
        else:
            m = item.payload
            if isinstance(m, RawxEpoch):
                self._fuse_rover(item.t_s, m)
            elif isinstance(m, NavPvt):
                self._last_pvt = m
            elif isinstance(m, IonoUtc):
                self.dgps.on_iono(m)

    def _predict(self, sample: ImuSample) -> None:
        s = self.prop.predict(sample)
        if self.bias_watch.after_predict(s.t_s, self.estimator, self.modes.mode == "dgps"):
            self.log.emit(s.t_s, "imu:bias_inconsistent",
                          "IMU bias inconsistent: uncertainty raised", SEVERITY_WARNING)
        # the solution is read on the output grid only (1/output_rate_hz of sim time): CSV row,
        # output-predictor anchor, mode check -- solution() is not free for the EKF
        rate = self.params.nav.output_rate_hz
        slot = math.floor((s.t_s - self.start_gps_s) * rate + 1e-6)
        if self._out_slot is not None and slot <= self._out_slot:
            return
        self._out_slot = slot
        sol = self.estimator.solution()
        self._last_sol = sol
        self.predictor.on_horizon(s.t_s, sol, self.plane.pos_enu(sol.pos_ecef_m),
                                  self.plane.vec_enu(sol.vel_ecef_mps))
        self._update_mode(sol)
        if "initialising" not in sol.flags:
            pl = self.integrity.levels(s.t_s, sol.pos_cov_enu_m2)
            self._judge_integrity(pl)
            self.files.write_solution(sol, sol.flags | self.integrity_alarm.flags, pl)
        if slot % max(1, int(round(rate))) == 0:
            self.files.flush()  # once a sim second: a killed process loses at most that

    def _approx_position(self) -> np.ndarray:
        sol = self._last_sol
        if (sol is not None and "initialising" not in sol.flags
                and np.all(np.isfinite(sol.pos_ecef_m))):
            return np.asarray(sol.pos_ecef_m, float)
        if self._last_pvt is not None and self._last_pvt.fix_type >= 3:
            p = self._last_pvt
            return geodetic_to_ecef(math.radians(p.lat_deg), math.radians(p.lon_deg), p.height_m)
        if self.dgps.base_pos_ecef_m is not None:
            return self.dgps.base_pos_ecef_m
        return self.base_pos_fallback

    def _fuse_rover(self, t_s: float, rawx: RawxEpoch) -> None:
        if self._last_rawx_s is not None and t_s <= self._last_rawx_s:
            # an epoch again (a link's retransmission: the duplication fault) or one older than
            # the last: a receiver's epochs only advance, and one fused twice would count twice
            self.fusion["rover_epochs_duplicate"] += 1
            return
        self._last_rawx_s = t_s
        self.fusion["rover_epochs"] += 1
        prop = self.prop
        if prop.last_pred_t is None:
            self.fusion["rover_epochs_before_imu"] += 1
            return
        prop.predict_to(t_s)
        off = week_off(rawx, t_s)
        if off != self._rawx_week_off:  # the receiver's week not believed (drivers.ubx)
            self._rawx_week_off = off
            if off:
                self.log.emit(t_s, "gnss_week:on", f"GNSS week {off:+d} wk off: not believed",
                              SEVERITY_WARNING)
            else:
                self.log.emit(t_s, "gnss_week:off", "GNSS week consistent again", SEVERITY_NOTICE)
        if rawx.leap_s:  # GPS - UTC for MAVLink's UTC stamps; a change is a leap second
            if self._leap_s is not None and rawx.leap_s != self._leap_s:
                self.log.emit(t_s, "gnss_leap", f"GPS-UTC now {rawx.leap_s} s (was {self._leap_s})",
                              SEVERITY_NOTICE)
            self._leap_s = int(rawx.leap_s)
            if self.mav is not None:
                self.mav.leap_s = self._leap_s
        # frozen data (every pseudorange bit-identical while the tag advances): not fused,
        # flagged, the mode coasts (checks.StuckDetector)
        det = self._stuck_det
        was = det.stuck
        if det.offer(t_s, {m.sv_id: m.pr_m for m in rawx.meas if m.gnss_id == 0 and m.pr_valid}):
            self.fusion["rover_epochs_stuck"] += 1
            if not was:
                self.log.emit(t_s, "gnss_stuck:on", "GNSS stuck: frozen measurements, not fused",
                              SEVERITY_WARNING)
                if self._last_sol is not None:
                    self._update_mode(self._last_sol)
            return
        if was:
            self.log.emit(t_s, "gnss_stuck:off", "GNSS measurements live again", SEVERITY_NOTICE)
        epoch = self.dgps.correct(rawx, prop.last_pred_t, self._approx_position())
        if self.params.est.use_carrier_smoothing:
            for prn in self.slips.slipped(rawx):
                if self.hatch.reset(prn):
                    self.fusion["hatch_resets_slip"] += 1
        if epoch is None:
            self.fusion["rover_epochs_unusable"] += 1
            return
        if self.params.est.use_carrier_smoothing:
            epoch = self.hatch.smooth(epoch)
            self.fusion["epochs_carrier_smoothed"] += 1
        records: list[InnovationRecord] = self.estimator.fuse_gnss(epoch)
        # the pseudorange records judge the epoch (bias watch, the test ratio on MAVLink); the
        # Doppler records ("dop:") go to the csv with them
        prs = [r for r in records if r.source.startswith("pr:")]
        self.fusion["gnss_epochs_fused"] += 1
        self.fusion["pseudoranges_offered"] += len(epoch.sats)
        self.fusion["innovations_fused"] += sum(1 for r in prs if r.fused)
        self.fusion["innovations_rejected"] += sum(1 for r in prs if r.rejected)
        self.fusion["doppler_records"] += len(records) - len(prs)
        self._last_test_ratio = max((r.test_ratio for r in prs), default=0.0)
        self.files.write_innovations(records)
        sol = self.estimator.solution()
        self._last_sol = sol
        self.integrity.on_epoch(t_s, snapshot_for_epoch(epoch, records, sol, self.plane.r_enu_ecef))
        self._update_mode(sol)
        if self.mav is not None:
            self.mav.gps_raw(t_s - self.start_gps_s,
                             gps_raw(epoch, sol, self._last_pvt, self.plane,
                                     self.dgps.correction_age_s(epoch.t_s)))

    # ------------------------------------------------------------------ wire watchdog
    def on_clock(self, gps_s: float) -> None:
        """The bench clock without an IMU sample (lockstep acks of the emulators; the wall clock
        in real time): checks the wires and keeps MAVLink going at its rates when the CAN stream
        is silent (the output is then the last prediction, flagged)."""
        if self._clock_gps_s is not None and gps_s <= self._clock_gps_s:
            return
        self._clock_gps_s = gps_s
        self._check_wires(gps_s, None)
        newest = self.horizon.newest_imu_s
        sparse = newest is not None and gps_s - newest > 1.5 * self.imu_drv.nominal_dt_s
        wire = self.watchdog.state
        # lost or slow IMU: MAVLink on the bench clock; a late (delayed) IMU keeps its rates on
        # the sample times.  A clock tick takes only its own slots (``clock=True``): samples
        # still to come (a delayed link; the clock's acks overtaking their frames) fill the rest
        if self.mav is not None and (wire["imu_lost"] or (sparse and not wire["imu_late"])):
            self.mav.tick(gps_s - self.start_gps_s, self.predictor.output, self.status,
                          clock=True)
            self.poll_mavlink(gps_s)

    def poll_mavlink(self, t_s: float | None = None) -> None:
        """What the GCSs sent, answered; then whether one still listens (``mavlink.gcs_link``,
        on the wall clock): STATUSTEXT when the link is lost or regained.  ``t_s``: the event's
        stamp (GPS s; default the newest IMU sample)."""
        mav = self.mav
        if mav is None:
            return
        mav.poll()
        change = mav.gcs.judge(time.monotonic(), self.params.nav.gcs_loss_s)
        if change is None:
            return
        if t_s is None:
            t_s = self.horizon.newest_imu_s if self.horizon.newest_imu_s is not None \
                else self.start_gps_s
        if change:
            self.log.emit(t_s, "gcs_link:off", "GCS link lost: no GCS HEARTBEAT", SEVERITY_WARNING)
        else:
            self.log.emit(t_s, "gcs_link:on", "GCS link regained", SEVERITY_NOTICE)

    def _check_wires(self, t_s: float, s: ImuSample | None) -> None:
        """The wire watchdog at ``t_s`` (``watchdog.py``); STATUSTEXT on every change."""
        nav = self.params.nav
        changes = self.watchdog.judge(
            t_s=t_s, clock_s=t_s if self._clock_gps_s is None else max(t_s, self._clock_gps_s),
            newest_imu_s=self.horizon.newest_imu_s, imu_arrived_s=self._imu_arrival_clock_s,
            imu_ever=self.t_first_imu is not None, gnss_through_s=self.horizon.through_s,
            use_dgps=nav.use_dgps, base_latency_s=nav.base_latency_s,
            dgps_max_age_s=nav.dgps_max_age_s, correction_age_s=self.dgps.correction_age_s,
            imu_status_ok=s.status_ok if s is not None else None)
        if not changes:
            return
        if any(c.wire == "imu_lost" and c.on for c in changes):
            # a sample cut by the loss is not completed by the frames of one 16 k samples later
            # (the same 4-bit counter): dropped here, on the bench clock's verdict (0.2 s without
            # a sample), not on a tighter clock bound: the IMU's ack may overtake frames still
            # in the CAN reader thread (measured: a whole sample lost at host load 18 with 40 ms)
            self.imu_drv.drop_partial()
        for c in changes:
            self.log.emit(t_s, f"wire:{c.wire}:{'on' if c.on else 'off'}", c.text,
                          SEVERITY_WARNING if c.on else SEVERITY_NOTICE)
        if self.mav is not None:
            self.mav.send_status_now(self.status)

    # ------------------------------------------------------------------ fault injection
    def _on_command(self, m) -> int:
        """A ground station's COMMAND_* (``fault_commands.FaultCommandBridge``)."""
        t = self._clock_gps_s if self._clock_gps_s is not None else self.start_gps_s
        return self.faults.on_command(m, t)

    # ------------------------------------------------------------------ modes and integrity
    def _update_mode(self, sol: NavSolution) -> None:
        self.modes.update(sol, self._stuck_det.stuck, self.estimator.last_clock_jump_m())

    def _judge_integrity(self, pl: ProtectionLevels) -> None:
        """The protection levels of one output row against the alert limits: availability
        counted, STATUSTEXT on each alarm transition (WARNING on, NOTICE cleared)."""
        self._pl = pl
        h_ok, v_ok = pl.available(self.integrity.limits)
        self.pl_rows["rows"] += 1
        self.pl_rows["h_available"] += h_ok
        self.pl_rows["v_available"] += v_ok
        changes = self.integrity_alarm.update(pl)
        for c in changes:
            self.log.emit(pl.t_s, f"integrity:{c.axis}pl_alarm:{'on' if c.on else 'off'}",
                          c.text, SEVERITY_WARNING if c.on else SEVERITY_NOTICE)
        if changes and self.mav is not None:
            self.mav.send_status_now(self.status)

    def status(self) -> NavStatus:
        return nav_status(mode=self.modes.mode, sol=self._last_sol, imu_drv=self.imu_drv,
                          ubx_drv=self.ubx_drv, rtcm_drv=self.rtcm_drv, wire=self.watchdog.state,
                          checks=self.imu_checks, sats_excluded=self.modes.excluded,
                          test_ratio_max=self._last_test_ratio, pl=self._pl,
                          alarm=self.integrity_alarm)

    # ------------------------------------------------------------------ parameters
    def _on_param_set(self, pid: str, value: float) -> None:
        nav = self.params.nav
        self.horizon.delay_s = nav.horizon_delay_s
        self.dgps.max_age_s = nav.dgps_max_age_s
        self.dgps.use_dgps = nav.use_dgps
        self.dgps.elev_mask_rad = math.radians(nav.elev_mask_deg)
        self.dgps.dgps_sigma_m = nav.dgps_sigma_m
        self.dgps.pr_sigma.floor_m = nav.rx_code_sigma_m
        self.dgps.standalone_sigma_m = nav.standalone_sigma_m
        cfg = self.params.est
        self.estimator.set_config(cfg)  # gates, noise, integrity from the next step
        if cfg.hatch_window != self.hatch.window:
            self.hatch = HatchBank(cfg.hatch_window)
        t = self.prop.last_pred_t or self.start_gps_s
        self.param_changes.append((t, pid, value))
        self.log.emit(t, "param_set", f"param {pid} = {value:g}", SEVERITY_INFO)

    # ------------------------------------------------------------------ the end
    def finish(self) -> None:
        """Drain the horizon to the newest IMU sample and flush the CSVs."""
        for item in self.horizon.iter_ready(drain=True):
            self._release(item)
        self.files.flush()
        self.wall1 = time.perf_counter()

    def close(self) -> None:
        self.files.close()
        if self.mav is not None:
            self.mav.close()

    def report(self) -> dict:
        return nav_report.build(self)
