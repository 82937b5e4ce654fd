"""A deterministic sensor simulator for the nav-computer process tests (PX4 EKF2's test habit):
straight, level, unaccelerated flight due east from the scenario origin, seen through the real
wire codecs -- CAN frames (``imu_can.encode_sample``), UBX RXM-RAWX (``ubx.encode_rawx``) and
RTCM 1005 / 1019 / 1004 (``rtcm3.encode_*``) -- with satellites of the nominal constellation and
an error that is common to both receivers (SA-like, per satellite) so DGPS has something to
cancel.  Every error is a fixed function of PRN and time (the optional rover code noise is a
seeded normal draw per PRN and time, the same on every call).  Optionally a carrier phase
(noiseless, same range/clock/common error as the code, integer ambiguity, cycle slips).

Also ``FakeEstimator``: a test double of the ``Estimator`` protocol (weighted least-squares
snapshot fix per epoch, dead reckoning on the simulator's known velocity between them) so that the
process plumbing is tested without
depending on the estimators' tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from archytas.contracts import imu_can, rtcm3, ubx
from archytas.frames import C_MPS, ecef_to_enu_matrix, enu_to_ecef, geodetic_to_ecef
from archytas.gnss.constellation import Constellation
from archytas.gnss.ephemeris import EphemerisSet, sat_states_for_receiver
from archytas.scenario import dump_scenario_toml, load_scenario
from archytas.wirelog import CanLogWriter, FrameLogWriter
from nav_computer.dgps import az_el
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.types import GnssEpoch, ImuSample, InnovationRecord, NavSolution

G_MPS2 = 9.80665


def scenario(name: str = "half-doublet"):
    """The scenario with a zero-latency datalink: WireSim delivers each base epoch at its own
    time; its synthetic receiver's prStdev is its code noise, so no datasheet floor under it."""
    from dataclasses import replace

    sc = load_scenario(name)
    return replace(sc, gnss=replace(sc.gnss, correction_latency_s=0.0),
                   nav=replace(sc.nav, rx_code_sigma_m=0.0))


def common_error_m(prn: int, t_s: float) -> float:
    """SA-like error common to rover and base: tens of metres, slowly varying, per satellite."""
    return 30.0 * math.sin(0.01 * t_s + prn) + 5.0 * prn % 7


@dataclass
class WireSim:
    sc: object
    speed_e_mps: float = 50.0
    alt_m: float = 150.0
    rover_clock_m: float = 1234.5
    rover_drift_mps: float = 0.3
    base_clock_m: float = -987.0
    base_drift_mps: float = -0.2
    common_errors: bool = True
    elev_mask_deg: float = 10.0
    counter: int = 0
    carrier: bool = False  # RXM-RAWX carries a (noiseless) carrier phase
    code_noise_m: float = 0.0  # rover code noise 1-sigma (seeded normal per PRN and time)
    doppler: bool = False  # RXM-RAWX carries the Doppler of the pseudorange rate (else 0 Hz)
    noise_seed: int = 0
    slips: list = field(default_factory=list)
    # the IMU_STATUS rate field (wires() sets it)  # (prn, t_s, cycles): carrier slip from t_s on
    imu_rate_hz: float = 200.0
    const: Constellation = field(init=False)

    def __post_init__(self):
        self.t0 = self.sc.time.start_gps.seconds
        self.const = Constellation(self.t0)
        o = self.sc.origin
        self.o = o
        self.r_enu = ecef_to_enu_matrix(o.lat_rad, o.lon_rad)
        b = self.sc.reference_station
        self.base_ecef = geodetic_to_ecef(b.lat_rad, b.lon_rad, b.alt_m)

    # -------------------------------------------------------------- truth
    def pos_enu(self, t_s: float) -> np.ndarray:
        return np.array([self.speed_e_mps * (t_s - self.t0), 0.0, self.alt_m])

    def vel_enu(self) -> np.ndarray:
        return np.array([self.speed_e_mps, 0.0, 0.0])

    def pos_ecef(self, t_s: float) -> np.ndarray:
        return enu_to_ecef(self.pos_enu(t_s), self.o.lat_rad, self.o.lon_rad, self.o.alt_m)

    # -------------------------------------------------------------- IMU
    def imu_frames(self, t_s: float) -> list:
        w = imu_can.ImuWireSample(
            sample_time_s=t_s, accel_body_mps2=(0.0, 0.0, -G_MPS2), gyro_body_radps=(0.0, 0.0, 0.0),
            incl_roll_rad=0.0, incl_pitch_rad=0.0, heading_rad=math.pi / 2,
            rate_hz=int(round(self.imu_rate_hz)),
            grade="tactical")
        self.counter += 1
        return imu_can.encode_sample(w, self.counter)

    # -------------------------------------------------------------- GNSS
    def ephemerides(self, t_s: float):
        return [self.const.broadcast(p, t_s) for p in self.const.prns]

    def visible(self, t_s: float, rx: np.ndarray) -> list:
        ephs = self.ephemerides(t_s)
        ss = sat_states_for_receiver(EphemerisSet(ephs), t_s, rx)
        _, el = az_el(rx, ss.pos_ecef_m)
        return [e for e, x in zip(ephs, el, strict=False) if x > math.radians(self.elev_mask_deg)]

    def pseudoranges(self, t_s: float, rx: np.ndarray, clock_m: float,
                     ephs: list) -> dict[int, float]:
        ss = sat_states_for_receiver(EphemerisSet(ephs), t_s, rx)
        out = {}
        for k, e in enumerate(ephs):
            err = common_error_m(e.prn, t_s) if self.common_errors else 0.0
            out[e.prn] = float(ss.range_m[k] - C_MPS * ss.clock_s[k] + clock_m + err)
        return out

    def rover_clock(self, t_s: float) -> float:
        return self.rover_clock_m + self.rover_drift_mps * (t_s - self.t0)

    def base_clock(self, t_s: float) -> float:
        return self.base_clock_m + self.base_drift_mps * (t_s - self.t0)

    def rawx_frame(self, t_s: float, drop_prns: tuple[int, ...] = ()) -> bytes:
        rx = self.pos_ecef(t_s)
        ephs = [e for e in self.visible(t_s, rx) if e.prn not in drop_prns]
        prs = self.pseudoranges(t_s, rx, self.rover_clock(t_s), ephs)
        week = int(t_s // 604800)
        meas = []
        for p, pr in prs.items():
            cp, cp_ok, lock = 0.0, False, 10000
            if self.carrier:
                # carrier = the same range, clocks and common error as the code (no iono in this
                # sim), noiseless, plus an integer ambiguity; a slip adds cycles and restarts lock
                slips = [s for s in self.slips if s[0] == p and s[1] <= t_s]
                amb = 1000 * p + sum(s[2] for s in slips)
                lock = int(round((t_s - max([self.t0] + [s[1] for s in slips])) * 1000.0))
                cp, cp_ok = pr / L1_WAVELENGTH_M + amb, True
            noise = 0.0
            if self.code_noise_m > 0.0:  # seeded per (PRN, time): identical on every call
                noise = float(np.random.default_rng((self.noise_seed, p, round(t_s * 1e3)))
                              .normal(0.0, self.code_noise_m))
            do_hz = 0.0
            if self.doppler:  # -rate / lambda, the rate by a central difference of the model
                h = 0.05
                up = self.pseudoranges(t_s + h, self.pos_ecef(t_s + h),
                                       self.rover_clock(t_s + h), [e for e in ephs if e.prn == p])
                dn = self.pseudoranges(t_s - h, self.pos_ecef(t_s - h),
                                       self.rover_clock(t_s - h), [e for e in ephs if e.prn == p])
                do_hz = -(up[p] - dn[p]) / (2.0 * h) / L1_WAVELENGTH_M
            meas.append(ubx.RawxMeasurement(
                gnss_id=0, sv_id=p, pr_m=pr + noise, cp_cycles=cp, do_hz=do_hz, cno_dbhz=45,
                locktime_ms=min(lock, 64500), pr_valid=True, cp_valid=cp_ok, half_cyc=cp_ok,
                pr_std_idx=4))
        return ubx.encode_rawx(ubx.RawxEpoch(rcv_tow_s=t_s - week * 604800, week=week, leap_s=18,
                                             clk_reset=False, meas=tuple(meas)))

    def station_frame(self) -> bytes:
        return rtcm3.encode_1005(rtcm3.StationPosition(station_id=7,
                                                       arp_ecef_m=tuple(self.base_ecef)))

    def ephemeris_frames(self, t_s: float) -> list[bytes]:
        return [rtcm3.encode_1019(e) for e in self.ephemerides(t_s)]

    def base_obs_frame(self, t_s: float) -> bytes:
        ephs = self.visible(t_s, self.base_ecef)
        prs = self.pseudoranges(t_s, self.base_ecef, self.base_clock(t_s), ephs)
        if self.carrier:  # the station's carrier alike (its own integers), locked from t0
            lock = rtcm3.lock_indicator(t_s - self.t0)
            sats = [rtcm3.RtcmSatObs(p, pr, pr + L1_WAVELENGTH_M * (700 * p - 5), lock, 45.0)
                    for p, pr in prs.items()]
        else:
            sats = [rtcm3.RtcmSatObs(p, pr, None, 127, 45.0) for p, pr in prs.items()]
        week = int(t_s // 604800)
        return rtcm3.encode_1004(rtcm3.observations_from(7, t_s - week * 604800, sats))

    # -------------------------------------------------------------- a whole flight
    def wires(self, duration_s: float, imu_rate_hz: float = 200.0, gnss_rate_hz: float = 1.0,
              base_until_s: float | None = None):
        """Events (t_s, wire, payload) in emission order: per IMU sample its seven CAN frames;
        at each GNSS second the base 1004 (after a 1005 + 1019s at the start) and the rover RAWX."""
        ev = []
        self.imu_rate_hz = imu_rate_hz
        n = int(round(duration_s * imu_rate_hz))
        ev.append((self.t0, "rtcm", self.station_frame()))
        for f in self.ephemeris_frames(self.t0):
            ev.append((self.t0, "rtcm", f))
        g_every = int(round(imu_rate_hz / gnss_rate_hz))
        for k in range(1, n + 1):
            t = self.t0 + k / imu_rate_hz
            for m in self.imu_frames(t):
                ev.append((t, "can", m))
            if k % g_every == 0:
                if base_until_s is None or t - self.t0 <= base_until_s:
                    ev.append((t, "rtcm", self.base_obs_frame(t)))
                ev.append((t, "ubx", self.rawx_frame(t)))
        return ev


def feed(nc, events) -> None:
    for _, wire, payload in events:
        if wire == "can":
            nc.on_can(payload)
        elif wire == "ubx":
            nc.on_ubx(payload)
        else:
            nc.on_rtcm(payload)


def run_nav(sc, events, out_dir: Path, estimator: str = "ekf"):
    """A NavComputer fed ``events`` (``wires()``'s form) to the end, finished and closed: its
    nav CSV at ``nc.files.nav_path``, ``nc.events``, ``nc.report()``."""
    from nav_computer.core import NavComputer

    nc = NavComputer(sc, estimator, out_dir)
    feed(nc, events)
    nc.finish()
    nc.close()
    return nc


def with_rawx(frame: bytes, **fields) -> bytes:
    """A RXM-RAWX frame re-encoded with some header fields replaced (week, leap_s, ...)."""
    from dataclasses import replace

    return ubx.encode_rawx(replace(ubx.UbxDecoder().feed(frame), **fields))

class FakeEstimator:
    """Test double of ``nav_computer.types.Estimator``: weighted least-squares snapshot fix."""

    name = "fake"

    def __init__(self, origin_ecef_m: np.ndarray, r_enu_ecef: np.ndarray):
        self.pos = np.asarray(origin_ecef_m, float).copy()
        self.clock = 0.0
        self.t = 0.0
        self.r = r_enu_ecef
        self.init = False
        self.flags: frozenset[str] = frozenset({"initialising"})
        self.used: tuple[int, ...] = ()
        self.predicts: list[tuple[float, float]] = []
        self.epochs: list[GnssEpoch] = []

    def predict(self, imu: ImuSample) -> None:
        if self.init:  # dead reckoning on the known velocity (50 m/s east)
            self.pos = self.pos + self.r.T @ np.array([50.0, 0.0, 0.0]) * imu.dt_s
        self.t = imu.t_s
        self.predicts.append((imu.t_s, imu.dt_s))

    def fuse_gnss(self, epoch: GnssEpoch) -> list[InnovationRecord]:
        self.epochs.append(epoch)
        sats = epoch.sats
        x = np.r_[self.pos, self.clock]
        for _ in range(8):
            sp = np.array([s.sat_pos_ecef_m for s in sats])
            d = sp - x[:3]
            rho = np.linalg.norm(d, axis=1)
            h = np.hstack([-d / rho[:, None], np.ones((len(sats), 1))])
            res = np.array([s.pseudorange_m for s in sats]) - (rho + x[3])
            w = np.array([1.0 / s.sigma_m**2 for s in sats])
            dx = np.linalg.solve(h.T @ (w[:, None] * h), h.T @ (w * res))
            x = x + dx
        self.pos, self.clock, self.init = x[:3], x[3], True
        self.flags = frozenset({"dgps" if epoch.differential else "standalone"})
        self.used = tuple(s.prn for s in sats)
        return [InnovationRecord(epoch.t_s, f"pr:G{s.prn:02d}", s.pseudorange_m, s.sigma_m**2,
                                 float(r), s.sigma_m**2, float(r * r / (25 * s.sigma_m**2)),
                                 True, False) for s, r in zip(sats, res, strict=False)]

    # the rest of the protocol: a snapshot fix has no IMU error model and takes no parameters
    def set_config(self, config) -> None:
        return None

    def mark_unmeasured(self, dt_s: float, accel_hold_s: float, gyro_hold_s: float) -> None:
        return None

    def unmeasured_s(self) -> float | None:
        return None

    def bias_estimates(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def raise_bias_uncertainty(self, accel_sigma_mps2: float, gyro_sigma_radps: float) -> bool:
        return False

    def last_clock_jump_m(self) -> float:
        return 0.0

    def report_extra(self, start_gps_s: float = 0.0) -> dict:
        return {}

    def solution(self) -> NavSolution:
        return NavSolution(self.t, self.pos.copy(), self.r.T @ np.array([50.0, 0.0, 0.0]),
                           0.0, 0.0, math.pi / 2, np.eye(3), np.eye(3), self.clock,
                           flags=self.flags, sats_used=self.used)


def record_run_folder(run: Path, events, sc) -> None:
    """Write ``events`` (sim t, wire, payload) as a run folder replay reads (scenario.toml, can.log,
    rover.ubx, base.rtcm3) through the recorder's own writers."""
    run.mkdir(parents=True, exist_ok=True)
    (run / "scenario.toml").write_text(dump_scenario_toml(sc))
    can_w = CanLogWriter(run / "can.log")
    ubx_w = FrameLogWriter(run / "rover.ubx")
    rtcm_w = FrameLogWriter(run / "base.rtcm3")
    for _, wire, payload in events:
        {"can": can_w, "ubx": ubx_w, "rtcm": rtcm_w}[wire].write(payload)
    for w in (can_w, ubx_w, rtcm_w):
        w.close()


def play_into_loop(loop, stream, on_chunk=None, chunk_s: float = 0.1) -> None:
    """Feed a ``LiveLoop`` the (bench time, order, wire, payload) events of ``stream`` in order,
    as its reader threads would: taken in chunks of ``chunk_s`` of bench time (the queue drained
    at each chunk's start, then ``on_chunk()``), CAN frames counted as the CAN reader counts
    them (``LiveLoop.arrive``), acks as the IMU emulator's (an ack's payload: its sim time, or
    (sim time, frames sent)); drained at the end and the held frames flushed."""
    chunk = 0
    for bench, _, wire, payload in stream:
        if int(bench / chunk_s) != chunk:
            chunk = int(bench / chunk_s)
            while loop.q.qsize():
                loop.step(timeout=0.0)
            if on_chunk is not None:
                on_chunk()
        if wire == "can":
            loop.arrive(payload)
        elif wire == "ack":
            loop.enqueue("ack", ("imu_can", *payload) if isinstance(payload, tuple)
                         else ("imu_can", payload))
        else:
            loop.enqueue(wire, payload)
    while loop.q.qsize():
        loop.step(timeout=0.0)
    loop.flush_held()


def lockstep_fake_loop(run_dir: Path):
    """(scenario, NavComputer with a ``FakeEstimator``, lockstep ``LiveLoop`` on no bus) for the
    IMU-clock tests; the GNSS sources already acked far ahead (their horizon out of the way)."""
    from nav_computer.core import NavComputer
    from nav_computer.live import LiveLoop
    from nav_computer.output import TangentPlane

    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", run_dir, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     mavlink_endpoints=[], mavlink_allow_unsigned=True)
    loop = LiveLoop(nc, object(), gnss_sources=("gps_receiver", "reference_station"))
    for src in ("gps_receiver", "reference_station"):
        loop.enqueue("ack", (src, 1e6))
    return sc, nc, loop
