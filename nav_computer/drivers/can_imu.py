"""IMU driver: CAN frames -> ``ImuSample`` through the shared codec
(``archytas.contracts.imu_can.ImuCanDecoder``: CRC-8, rolling counter, DLC, range checks).

Time tag: the sample time carried in IMU_TIME (GPS seconds, the bench clock), never the arrival
time.  ``dt_s`` is the interval from the previous accepted sample (the nominal interval for the
first one), so a lost sample simply makes one longer step.

Speed: the shared codec unpacks with code compiled from the DBC (``ImuCanDecoder(fast=True)``,
its default, proven identical to cantools' decode by the codec's own tests);
``fast_decode=False`` selects cantools' reference decode (bench/bench_nav_replay.py compares).

Other traffic on the bus: a frame of another node (an identifier outside the DBC) is ignored and
counted (``foreign_frames``; the decoder's ``unknown_id``).  Error frames, as SocketCAN reports
them (``archytas.bus.can_bus.error_frame_classes``), are not fed to the decoder (they are the
controller's reports, not another node's frames) but counted by class; a ``bus_off`` one sets
``bus_off`` until a ``restarted`` error frame or the next decoded sample (the controller is back).
The loss of the wire itself is the nav computer's watchdog (no sample for its time), whatever the
cause: bus-off, the interface down, a silent IMU.  The bus's own counters (receive buffer, kernel
drops) are ``archytas.bus.can_bus.can_bus_stats(bus)``; ``report(bus_stats)`` carries them.
"""

from __future__ import annotations

from collections import Counter

import can
import numpy as np

from archytas.bus.can_bus import error_frame_classes
from archytas.contracts.imu_can import ImuCanDecoder, ImuWireSample
from nav_computer.types import ImuSample


def to_imu_sample(w: ImuWireSample, dt_s: float) -> ImuSample:
    return ImuSample(
        t_s=w.sample_time_s,
        dt_s=dt_s,
        accel_body_mps2=np.array(w.accel_body_mps2, dtype=float),
        gyro_body_radps=np.array(w.gyro_body_radps, dtype=float),
        incl_roll_rad=float(w.incl_roll_rad),
        incl_pitch_rad=float(w.incl_pitch_rad),
        heading_rad=float(w.heading_rad),
        status_ok=bool(w.status_ok),
    )


class CanImuDriver:
    """``feed(msg)`` -> ``ImuSample`` when a sample completes, else None.  Never raises."""

    def __init__(self, nominal_rate_hz: float = 200.0, decoder: ImuCanDecoder | None = None,
                 fast_decode: bool = True):
        if decoder is None:
            decoder = ImuCanDecoder(fast=fast_decode)
        self.decoder = decoder
        self.nominal_dt_s = 1.0 / nominal_rate_hz
        self.frames_received = 0
        self.samples = 0
        self.samples_status_bad = 0
        self._last_t_s: float | None = None
        self.last_wire: ImuWireSample | None = None
        self.error_frames: Counter[str] = Counter()
        self.bus_off = False
        self.bus_off_events = 0

    def feed(self, msg: can.Message) -> ImuSample | None:
        self.frames_received += 1
        if msg.is_error_frame:  # the controller's report, not a frame of any node
            self._on_error_frame(msg)
            return None
        w = self.decoder.feed(msg)
        if w is None:
            return None
        self.bus_off = False
        dt = self.nominal_dt_s if self._last_t_s is None else w.sample_time_s - self._last_t_s
        self._last_t_s = w.sample_time_s
        self.samples += 1
        if not w.status_ok:
            self.samples_status_bad += 1
        self.last_wire = w
        return to_imu_sample(w, dt)

    def drop_partial(self) -> int:
        """The wire was declared lost: a partial sample is not completed by later frames
        (``ImuCanDecoder.drop_partial``); the frames dropped."""
        return self.decoder.drop_partial()

    def _on_error_frame(self, msg: can.Message) -> None:
        classes = error_frame_classes(msg) or ["unclassified"]
        self.error_frames.update(classes)
        if "bus_off" in classes:
            if not self.bus_off:
                self.bus_off_events += 1
            self.bus_off = True
        elif "restarted" in classes:
            self.bus_off = False

    @property
    def rejected(self) -> Counter[str]:
        return Counter(self.decoder.rejected)

    def report(self, bus_stats: dict | None = None) -> dict:
        """The driver's figures; ``bus_stats``: ``can_bus_stats(bus)`` of the bus it reads."""
        rej = self.rejected
        out = {
            "frames_received": self.frames_received,
            "frames_accepted": int(self.decoder.accepted),
            "frames_rejected": int(sum(v for k, v in rej.items() if k != "counter_jump")),
            "rejected_by_reason": dict(sorted(rej.items())),
            "samples": self.samples,
            "samples_status_bad": self.samples_status_bad,
            "lost_samples": int(self.decoder.lost_samples),
            "foreign_frames": int(rej.get("unknown_id", 0)),
            "error_frames_by_class": dict(sorted(self.error_frames.items())),
            "bus_off_events": self.bus_off_events,
            "bus_off": self.bus_off,
        }
        if bus_stats:
            out["bus"] = dict(bus_stats)
        return out
