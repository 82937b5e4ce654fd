"""The IMU node: truth in (Zenoh), CAN frames out (python-can), lockstep node ``imu_can``.

``ImuEmitter`` is the bus-free core (tested directly): it turns each truth sample into the IMU
samples due since the previous one and their CAN frames.  Sample times lie on the GPS-time grid
k / rate_hz (integer k).  Truth comes at 200 Hz on that grid's 5 ms steps, so:

- 200 Hz: every truth sample is one IMU sample, no interpolation;
- 100 Hz: every other truth sample (the sensor's own noise is generated at 100 Hz, so nothing
  aliases but the truth's dynamics, which lie far below 50 Hz);
- 400 Hz (or any rate between): samples between two truth samples are linear interpolations of
  rates, specific force and attitude (yaw unwrapped); a sample at a truth time uses it as is.

The first IMU sample is the first grid point at or after the first truth sample.  The random
streams come from the scenario seed (``numpy.random.default_rng([seed, IMU_STREAM])``).

Hot path (per sample, no numpy): ``ImuModel.step`` (plain floats, noise drawn in blocks) ->
``ImuFrameEncoder.payloads`` (packing compiled from the DBC, CRC) -> ``can.Message`` -> the bus.
Faults (docs/faults.md section 3): with a ``FaultBoard``, device faults
(``ImuFaultApplier``) act on the analog values inside ``ImuModel.step`` (before saturation and
quantisation) and link faults in ``FaultyCanSender``; one cheap board query per sample decides,
so a run without an active fault takes the plain path and draws nothing from the fault streams.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter

import can

from archytas.contracts import imu_can as wire
from archytas.contracts.truth import TruthState
from archytas.node import NodeContext

from .model import ImuModel, Vibration

IMU_STREAM = 0x494D55  # "IMU": the IMU's sub-stream of the scenario seed
SECONDS_PER_WEEK = 604_800.0
BITS_EVERY = 64  # the exact stuffed frame length is computed on one sample in BITS_EVERY
# device faults applied inside the sensor model (ImuFaultApplier); the rest are the link's
DEVICE_KINDS = frozenset(("scale_error", "accel_bias_step", "gyro_bias_step", "noise_increase",
                          "spikes", "garbage", "stuck_axis", "off"))
_AXES = {"x": (True, False, False), "y": (False, True, False), "z": (False, False, True),
         "all": (True, True, True)}
_NO_HOLD = (False, False, False)


def truth_gps_s(ts: TruthState) -> float:
    return ts.gps_week * SECONDS_PER_WEEK + ts.gps_tow_s


def imu_rng(seed: int):
    import numpy as np

    return np.random.default_rng([int(seed), IMU_STREAM])


class ImuEmitter:
    """Truth samples in order -> CAN frames of the IMU samples due (see module doc).

    ``board`` + ``applier`` (optional): the IMU device faults (``archytas.faults``)."""

    def __init__(self, model: ImuModel, db=None, board=None, applier=None) -> None:
        self.model = model
        self.rate_hz = model.rate_hz
        self.encoder = wire.ImuFrameEncoder(db)
        self.board = board
        self.applier = applier
        self._prev: tuple[float, tuple] | None = None
        self._next_k: int | None = None
        self.samples = 0
        self.frames = 0
        self.bits = 0
        self.frames_measured = 0
        self.saturated_samples = 0
        self.fault_samples = 0
        self.fault_samples_by_kind: Counter[str] = Counter()
        self.first_sample_s: float | None = None
        self.last_sample_s: float | None = None
        self.active: list | None = None  # the board's active faults at the last sample's time

    def due_times(self, t_gps_s: float) -> list[float]:
        k_now = math.floor(t_gps_s * self.rate_hz + 1e-6)
        if self._next_k is None:
            self._next_k = math.ceil(t_gps_s * self.rate_hz - 1e-6)
        out = []
        while self._next_k <= k_now:
            out.append(self._next_k / self.rate_hz)
            self._next_k += 1
        return out

    def on_truth(self, ts: TruthState) -> list[can.Message]:
        t_now = ts.gps_week * SECONDS_PER_WEEK + ts.gps_tow_s
        w, f = ts.omega_body_radps, ts.specific_force_body_mps2
        x_now = (w[0], w[1], w[2], f[0], f[1], f[2], ts.yaw_rad)
        times = self.due_times(t_now)
        prev = self._prev
        self._prev = (t_now, x_now)
        if not times:
            return []
        if self.first_sample_s is None:
            self.first_sample_s = times[0]
        self.last_sample_s = times[-1]
        if len(times) == 1 and abs(times[0] - t_now) < 1e-6:  # the 200 Hz case
            return self._sample(times[0], x_now)
        out: list[can.Message] = []
        for t in times:
            if abs(t - t_now) < 1e-6 or prev is None:
                x = x_now
            else:
                t0, x0 = prev
                a = (t - t0) / (t_now - t0)
                yaw1 = x0[6] + math.remainder(x_now[6] - x0[6], 2 * math.pi)  # yaw unwrapped
                x = tuple(x0[i] + a * (x_now[i] - x0[i]) for i in range(6)) + (
                    x0[6] + a * (yaw1 - x0[6]),)
            out.extend(self._sample(t, x))
        return out

    def _sample(self, t: float, x: tuple) -> list[can.Message]:
        hook = None
        b = self.board
        if b is not None and self.applier is not None:
            t_sim = b.sim_s(t)
            active = self.active = b.all_active(t_sim)
            kinds = [f.kind for f in active
                     if f.target == "imu_can" and f.kind in DEVICE_KINDS] if active else None
            if kinds:
                hook = self._hook(t_sim)
                self.fault_samples += 1
                self.fault_samples_by_kind.update(set(kinds))
        v = self.model.step(t, x[0], x[1], x[2], x[3], x[4], x[5], x[6], hook)
        msgs = self.encoder.messages(self.samples, *v)
        self.samples += 1
        if v[17] or v[18] or v[19]:  # accel / gyro / incl saturated
            self.saturated_samples += 1
        if self.samples % BITS_EVERY == 1:  # exact stuffed length, one sample in BITS_EVERY
            self.bits += sum(wire.can_frame_bits(m.arbitration_id, m.data) for m in msgs)
            self.frames_measured += len(msgs)
        self.frames += len(msgs)
        return msgs

    def _hook(self, t_sim: float):
        """The model's fault door for one sample: ImuFaultApplier on the analog values."""
        applier, board = self.applier, self.board

        def hook(acc_nn, gyr_nn, acc_n, gyr_n, roll, pitch, heading):
            o = applier.apply(t_sim, acc_nn, gyr_nn, acc_n, gyr_n, roll, pitch, heading)
            a_hold, g_hold = [False] * 3, [False] * 3
            for f in board.active("stuck_axis", t_sim, "imu_can"):
                s, ax = f.params["sensor"], _AXES[f.params["axis"]]
                for hold, sensor in ((a_hold, "accel"), (g_hold, "gyro")):
                    if s in ("all", sensor):
                        for i in range(3):
                            hold[i] = hold[i] or ax[i]
            if not o.accel_valid:
                a_hold = [True] * 3
            if not o.gyro_valid:
                g_hold = [True] * 3
            return (list(o.accel_body_mps2), list(o.gyro_body_radps), o.incl_roll_rad,
                    o.incl_pitch_rad, o.heading_rad,
                    (o.accel_valid, o.gyro_valid, o.incl_valid, o.heading_valid),
                    a_hold if any(a_hold) else None, g_hold if any(g_hold) else None)

        return hook

    def report(self) -> dict:
        span = ((self.last_sample_s - self.first_sample_s) + 1.0 / self.rate_hz
                if self.first_sample_s is not None else 0.0)
        mean_bits = self.bits / self.frames_measured if self.frames_measured else 0.0
        return {
            "grade": self.model.grade.name,
            "rate_hz": self.rate_hz,
            "samples": self.samples,
            "frames_produced": self.frames,
            "frames_sent": self.frames,  # the node replaces it by what left the link shim
            "saturated_samples": self.saturated_samples,
            "fault_samples": self.fault_samples,
            "fault_samples_by_kind": dict(sorted(self.fault_samples_by_kind.items())),
            "mean_frame_bits": round(mean_bits, 2),
            "bus_load_measured": (round(mean_bits * self.frames / span / wire.BITRATE_BPS, 5)
                                  if span > 0 else 0.0),
            "bus_load_worst_case": round(wire.bus_load(self.rate_hz), 5),
            "frames_per_sample": wire.FRAMES_PER_SAMPLE,
            "can_ids": [hex(i) for i in wire.FRAME_IDS],
        }


def main(ctx: NodeContext) -> int:
    from archytas.bus.can_bus import can_bus_stats, open_can_bus
    from archytas.bus.zenoh_bus import open_client
    from archytas.faults import FaultBoard, rng_for
    from archytas.faults.can_link import FaultyCanSender
    from archytas.faults.imu_effects import ImuFaultApplier
    from archytas.node_loop import SilentUntilResume, run_truth_loop

    sc = ctx.scenario
    bus = open_can_bus(receive=False)  # it only sends: nothing queues on its socket
    session = open_client(ctx.zenoh_endpoint)
    board = FaultBoard(ctx.node, sc, session)
    applier = ImuFaultApplier(board, rng_for(sc, ctx.node, "imu_faults"))
    sender = FaultyCanSender(bus, board, rng_for(sc, ctx.node, "can_link"),
                             count_ids=frozenset(wire.FRAME_IDS))
    model = ImuModel(sc.imu.grade, sc.imu.rate_hz, imu_rng(sc.seed), vibration=Vibration())
    emitter = ImuEmitter(model, board=board, applier=applier)
    wall0 = time.monotonic()
    cpu0 = time.process_time()

    # fast mode: one truth step's frames (a sample's seven) leave in one datagram where the bus
    # can (``LoopbackCanBus.coalesce``: the frames byte for byte, a seventh of the syscalls and
    # wake-ups); realtime mode and SocketCAN send frame by frame
    coalesce = getattr(bus, "coalesce", None) if ctx.lockstep else None

    def on_truth(ts: TruthState) -> None:
        msgs = emitter.on_truth(ts)  # the last sample is at the truth time: its board query holds
        if coalesce is None:
            sender.send_frames(msgs, board.sim_s(truth_gps_s(ts)), emitter.active)
            return
        with coalesce():
            sender.send_frames(msgs, board.sim_s(truth_gps_s(ts)), emitter.active)

    print(f"imu_can: grade {sc.imu.grade}, {sc.imu.rate_hz:g} Hz, bus {bus.channel_info}, "
          f"{len(board.scheduled())} fault(s) scheduled", flush=True)
    # restarted by the launcher (process_kill): silent until it comes back (acked meanwhile)
    resume = SilentUntilResume(on_truth)

    try:
        # the IMU's ack is the nav computer's clock while CAN is silent (bus-off): at 50 Hz, the
        # rate of its fastest MAVLink output, so that output keeps its rate through the silence
        # (each ack says how many IMU frames have left: the consumers apply it after them)
        stats = run_truth_loop(session, ctx.node, ctx.lockstep, resume, ack_period_s=0.02,
                               frames_sent=lambda: sender.id_frames_sent)
        sender.flush()
    finally:
        board.close()
        bus_stats = can_bus_stats(bus)
        bus.shutdown()
        session.close()
    rep = emitter.report()
    link = dict(sender.stats)
    rep.update({"frames_sent": link.get("sent", 0), "send_errors": link.get("send_error", 0),
                "link": link, "can_bus": bus_stats, "truth_samples": stats.get("truth_samples", 0),
                "wall_s": round(time.monotonic() - wall0, 3),
                "cpu_s": round(time.process_time() - cpu0, 3)})
    rep.update(board.report())
    if "stopped" in stats:
        rep["stopped"] = stats["stopped"]
    if resume.report() is not None:
        rep["restart"] = resume.report()
    ctx.write_report(rep)
    print(f"imu_can: {rep['samples']} samples, {rep['frames_sent']} frames sent, "
          f"bus load {100 * rep['bus_load_measured']:.1f} %", flush=True)
    return 0 if "stopped" not in stats else (0 if stats["stopped"].startswith("done") else 1)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run as: python -m emulators.imu_can")
