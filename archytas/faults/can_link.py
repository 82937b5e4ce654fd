"""FaultyCanSender: the CAN link faults, wrapped around the IMU emulator's ``bus.send``.

    sender = FaultyCanSender(bus, board, rng_for(scenario, "imu_can", "can_link"))
    for msg in encode_sample(sample, counter):
        sender.send(msg, truth.t_s)      # t_s: sim s of the sample (default: from msg.timestamp)
    ...
    sender.flush()                        # at the end: delayed frames still held go out

Kinds (contracts.faults): on ``can_bus`` frame_loss, corruption, delayed, jitter, reordering,
duplication (the frame sent again right after it), bus_off, babbling, intermittent,
counter_reset; on ``imu_can`` (the device's transmission) off (sensor=all), slow, delayed,
intermittent, counter_reset.  Pure apart from ``bus.send``:
the random draws come from the given numpy Generator and are made only while a fault that needs
them is active, so a fault-free run draws nothing and a faulted run is reproducible by seed.
Held frames (delay, jitter, reordering) are bounded by ``max_held``, by default sized to hold
``CAN_MAX_HOLD_S`` of the fastest IMU's frames (``MAX_HELD``), so that any delay the catalogue
accepts on a CAN target (at most ``CAN_MAX_DELAY_S``, plus a jitter) loses nothing; a frame that
does not fit (several delays stacked beyond that) is counted ``dropped_hold_full`` and said once
on stderr.  Babbling is generated on the fly at its rate, at most ``max_babble_per_send`` frames
per call (rate-limited: a babbler cannot exhaust memory).  ``stats`` counts every action.
"""

from __future__ import annotations

import heapq
import math
import sys
from collections import Counter
from typing import Any

import can
import numpy as np

from archytas.contracts.faults import CAN_MAX_HOLD_S
from archytas.contracts.imu_can import BITRATE_BPS, FRAME_IDS, FRAMES_PER_SAMPLE, frame_crc
from archytas.faults.board import FaultBoard

_IMU_IDS = frozenset(FRAME_IDS)
# the kinds this shim acts on (any target); while none is active and nothing is held,
# ``send_frames`` goes straight to the bus
LINK_KINDS = frozenset(("bus_off", "off", "intermittent", "slow", "babbling", "frame_loss",
                        "counter_reset", "corruption", "delayed", "jitter", "reordering",
                        "duplication"))
BABBLE_FRAME_BITS = 111  # classic 11-bit frame with 8 data bytes, no stuff bits (contracts.imu_can)
MAX_IMU_RATE_HZ = 400  # the scenario's upper bound on imu.rate_hz (archytas/scenario.py)
# CAN_MAX_HOLD_S of frames at the fastest IMU rate: 70,000 frames, ~25 MB when all are held
MAX_HELD = math.ceil(CAN_MAX_HOLD_S * MAX_IMU_RATE_HZ * FRAMES_PER_SAMPLE)


class FaultyCanSender:
    def __init__(self, bus: Any, board: FaultBoard, rng: np.random.Generator,
                 max_held: int = MAX_HELD,
                 max_babble_per_send: int = 256,
                 count_ids: frozenset[int] = frozenset()) -> None:
        self.bus = bus
        # frames put on the bus whose id is in ``count_ids`` (the device's own ids, whatever
        # fault sent them: a delayed frame counts when it leaves): the count its lockstep acks
        # carry (``contracts.clock.Ack.frames``), which a consumer counts the same way
        self.count_ids = count_ids
        self.id_frames_sent = 0
        self.board = board
        self.rng = rng
        self.max_held = max_held
        self.max_babble_per_send = max_babble_per_send
        self.stats: Counter[str] = Counter()
        self._held: list[tuple[float, int, can.Message]] = []  # heap (release sim s, seq, msg)
        self._behind: list[list[Any]] = []  # reordering: [frames still to overtake, msg]
        self._seq = 0
        self._loss_left = 0
        self._slow_epoch: float | None = None  # t_s of the epoch being decimated
        self._slow_keep = True
        self._slow_index: dict[str, int] = {}
        self._counter_base: dict[str, int] = {}  # counter_reset fault id -> counter at its start
        self._babble_sent: dict[str, int] = {}
        self._last_t = -math.inf
        self._fifo_s = -math.inf  # release time of the newest delayed frame

    # ----------------------------------------------------------------- public

    def send(self, msg: can.Message, t_s: float | None = None) -> None:
        """Send one frame through the active faults at sim time ``t_s``."""
        t = self.board.sim_s(msg.timestamp) if t_s is None else t_s
        self._last_t = max(self._last_t, t)
        self.stats["offered"] += 1
        self._babble(t)
        self._release(t)
        b = self.board
        if b.active("bus_off", t):
            self.stats["dropped_bus_off"] += 1
            return
        if any(f.params["sensor"] == "all" for f in b.active("off", t)):
            self.stats["dropped_off"] += 1
            return
        if self._intermittent_off(t):
            self.stats["dropped_intermittent"] += 1
            return
        if not self._slow_keeps(t):
            self.stats["dropped_slow"] += 1
            return
        if self._starved(t):
            self.stats["dropped_starved"] += 1
            return
        if self._lost(t):
            self.stats["dropped_loss"] += 1
            return
        msg = self._counter_reset(msg, t)
        msg = self._corrupt(msg, t)
        # a fixed delay keeps the order (FIFO: no frame overtakes one still held, even after the
        # fault ends); jitter draws each frame's latency independently, so it may reorder
        release = max(t + sum(f.params["delay_s"] for f in b.active("delayed", t)), self._fifo_s)
        self._fifo_s = release
        for f in b.active("jitter", t):
            release += float(self.rng.uniform(0.0, f.params["max_delay_s"]))
        if release > t:
            self._hold(release, msg)
            return
        for f in b.active("reordering", t):
            if self.rng.random() < f.params["probability"] and len(self._behind) < self.max_held:
                self._behind.append([f.params["depth"], msg])
                self.stats["reordered"] += 1
                return
        self._out(msg)
        for f in b.active("duplication", t):
            if f.target == "can_bus" and self.rng.random() < f.params["probability"]:
                self._bus_send(msg)
                self.stats["duplicated"] += 1
                break

    def idle(self, t_s: float, active: list | None = None) -> bool:
        """True when no link fault is active at ``t_s`` and no frame is held (one board query;
        ``active``: the caller's ``board.all_active(t_s)`` if it has just made it)."""
        if self._held or self._behind:
            return False
        for f in (self.board.all_active(t_s) if active is None else active):
            if f.kind in LINK_KINDS:
                return False
        return True

    def send_frames(self, msgs: list[can.Message], t_s: float, active: list | None = None) -> None:
        """Send one truth step's frames (the hot path of the IMU node): straight to the bus while
        ``idle(t_s)``, else frame by frame through ``send`` (each at its own sample time), and
        ``tick(t_s)`` when there is nothing to send, so held frames still leave.  ``active``:
        ``board.all_active(t_s)`` when the caller has it (saves the second query)."""
        if self.idle(t_s, active if msgs else None):
            self._loss_left = 0
            self._slow_epoch = None
            self._last_t = max(self._last_t, t_s)
            send, errors, ids, counted = self.bus.send, 0, self.count_ids, 0
            for m in msgs:
                try:
                    send(m)
                except can.CanError:
                    errors += 1
                    continue
                if m.arbitration_id in ids:
                    counted += 1
            self.id_frames_sent += counted
            st = self.stats
            st["offered"] += len(msgs)
            st["sent"] += len(msgs) - errors
            if errors:
                st["send_error"] += errors
            return
        if not msgs:
            self.tick(t_s)
        for m in msgs:
            self.send(m)

    def tick(self, t_s: float) -> None:
        """Advance time without a frame: releases delayed frames, lets a babbler babble."""
        self._last_t = max(self._last_t, t_s)
        self._babble(t_s)
        self._release(t_s)

    def flush(self) -> None:
        """Send every frame still held (end of run)."""
        while self._held:
            _, _, m = heapq.heappop(self._held)
            self._out(m, count_behind=False)
        for _, m in self._behind:
            self._bus_send(m)
        self._behind.clear()

    @property
    def held(self) -> int:
        return len(self._held) + len(self._behind)

    # ----------------------------------------------------------------- internals

    def _bus_send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
            self.stats["sent"] += 1
            if msg.arbitration_id in self.count_ids:
                self.id_frames_sent += 1
        except can.CanError:
            self.stats["send_error"] += 1

    def _out(self, msg: can.Message, count_behind: bool = True) -> None:
        self._bus_send(msg)
        if count_behind and self._behind:
            still = []
            for item in self._behind:
                item[0] -= 1
                if item[0] <= 0:
                    self._bus_send(item[1])
                else:
                    still.append(item)
            self._behind = still

    def _hold(self, release_s: float, msg: can.Message) -> None:
        if len(self._held) >= self.max_held:
            if not self.stats["dropped_hold_full"]:
                print(f"can link: {self.max_held} frames held, the delay exceeds what the link "
                      "holds; further delayed frames are dropped (counted dropped_hold_full)",
                      file=sys.stderr, flush=True)
            self.stats["dropped_hold_full"] += 1
            return
        self._seq += 1
        heapq.heappush(self._held, (release_s, self._seq, msg))
        self.stats["delayed"] += 1

    def _release(self, t: float) -> None:
        while self._held and self._held[0][0] <= t:
            _, _, m = heapq.heappop(self._held)
            self._out(m)

    def _intermittent_off(self, t: float) -> bool:
        for f in self.board.active("intermittent", t):
            on, off = f.params["on_s"], f.params["off_s"]
            if (f.elapsed_s(t) % (on + off)) < off:
                return True
        return False

    def _slow_keeps(self, t: float) -> bool:
        faults = self.board.active("slow", t)
        if not faults:
            self._slow_epoch = None
            return True
        if t != self._slow_epoch:  # a new sample (all its frames share the sample time)
            self._slow_epoch = t
            keep = True
            for f in faults:
                n = self._slow_index.get(f.fault_id, 0)
                self._slow_index[f.fault_id] = n + 1
                keep = keep and n % f.params["rate_divisor"] == 0
            self._slow_keep = keep
        return self._slow_keep

    def _lost(self, t: float) -> bool:
        faults = self.board.active("frame_loss", t)
        if not faults:
            self._loss_left = 0
            return False
        if self._loss_left > 0:
            self._loss_left -= 1
            return True
        for f in faults:
            if self.rng.random() < f.params["probability"]:
                self._loss_left = f.params["burst_frames"] - 1
                return True
        return False

    def _counter_reset(self, msg: can.Message, t: float) -> can.Message:
        faults = self.board.active("counter_reset", t)
        if not faults or msg.arbitration_id not in _IMU_IDS or msg.dlc != 8:
            return msg
        data = bytearray(msg.data)
        c = data[1] & 0x0F
        f = faults[-1]  # the newest reset rules
        base = self._counter_base.setdefault(f.fault_id, c)
        data[1] = (data[1] & 0xF0) | ((c - base) % 16)
        data[0] = frame_crc(msg.arbitration_id, data)
        self.stats["counter_rewritten"] += 1
        return _with_data(msg, data)

    def _corrupt(self, msg: can.Message, t: float) -> can.Message:
        for f in self.board.active("corruption", t):
            if self.rng.random() < f.params["probability"] and msg.dlc > 0:
                data = bytearray(msg.data)
                nbits = len(data) * 8
                k = min(f.params["n_bits"], nbits)
                for bit in self.rng.choice(nbits, size=k, replace=False):
                    data[int(bit) // 8] ^= 1 << (int(bit) % 8)
                self.stats["corrupted"] += 1
                return _with_data(msg, data)
        return msg

    def _babble_load(self, t: float) -> float:
        return (
            sum(f.params["rate_hz"] for f in self.board.active("babbling", t))
            * BABBLE_FRAME_BITS
            / BITRATE_BPS
        )

    def _starved(self, t: float) -> bool:
        return any(f.params["starve"] for f in self.board.active("babbling",
                                                                 t)) and self._babble_load(t) >= 1.0

    def _babble(self, t: float) -> None:
        for f in self.board.active("babbling", t):
            due = math.floor(f.elapsed_s(t) * f.params["rate_hz"])
            done = self._babble_sent.get(f.fault_id, 0)
            n = due - done
            if n <= 0:
                continue
            if n > self.max_babble_per_send:
                self.stats["babble_suppressed"] += n - self.max_babble_per_send
                n = self.max_babble_per_send
            self._babble_sent[f.fault_id] = due
            payload = self.rng.integers(0, 256, size=(n, 8), dtype=np.uint8)
            ts = self.board.start_gps_s + t
            for row in payload:
                self._bus_send(can.Message(timestamp=ts, arbitration_id=f.params["arbitration_id"],
                                           is_extended_id=False, dlc=8, data=bytes(row)))
                self.stats["babble_sent"] += 1


def _with_data(msg: can.Message, data: bytearray) -> can.Message:
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, dlc=msg.dlc, data=bytes(data),
                       channel=msg.channel)
