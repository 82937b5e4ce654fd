"""FaultyPublisher: link faults on a byte wire carried by Zenoh (UBX from the rover, RTCM 3 from
the reference station), wrapped around the emulator's publisher; PartitionGate for the receive
side of a ``partition`` fault.

    pub = FaultyPublisher(reliable_publisher(session, keys.ROVER_UBX), board,
                          rng_for(scenario, "gps_receiver", "ubx_link"), targets=("gps_receiver",))
    for frame in epoch_frames:
        pub.put(frame, truth.t_s)            # t_s: sim s of the epoch (all its frames share it)
    ...
    pub.flush()                               # at the end

Kinds applied (contracts.faults): ``off``, ``garbage`` (frame replaced by random bytes of the same
length), ``slow``, ``delayed``, ``intermittent`` on the device targets; ``corrections_stale``
(= off), ``corrections_delayed`` (= delayed), ``corrections_corrupt`` (bit flips: the UBX
checksum / RTCM CRC-24Q then fails) and ``slow``/``delayed``/``intermittent`` on ``dgps_link``;
``duplication`` (the frame published again right after it) and ``reordering`` (a frame held
until the next ``depth`` frames have gone out) on the device and ``dgps_link`` targets;
``partition`` (target zenoh, ``node`` = this board's node) drops everything.  The
other GNSS kinds are signal faults applied inside the emulator (archytas.faults.gnss_effects).
"""

from __future__ import annotations

import heapq
from collections import Counter
from collections.abc import Iterable
from typing import Any

import numpy as np

from archytas.faults.board import FaultBoard


class FaultyPublisher:
    def __init__(self, publisher: Any, board: FaultBoard, rng: np.random.Generator,
                 targets: Iterable[str] = ("gps_receiver",), max_held: int = 4096,
                 latency_s: float = 0.0) -> None:
        self.publisher = publisher
        self.board = board
        self.rng = rng
        self.targets = tuple(targets)
        self.max_held = max_held
        self.latency_s = float(latency_s)  # the link's nominal latency (every frame)
        self.stats: Counter[str] = Counter()
        self._held: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self._slow_epoch: float | None = None
        self._slow_keep = True
        self._slow_index: dict[str, int] = {}
        self._fifo_s = float("-inf")
        self._dup_t: float | None = None  # sim s of the put under way while duplication is on
        self._reorder_t: float | None = None  # the same while reordering is on
        self._overtaken: list[list] = []  # [frames still to overtake it, payload], held

    def _active(self, kind: str, t: float) -> list:
        return [f for f in self.board.active(kind, t) if f.target in self.targets]

    def put(self, payload: bytes, t_s: float) -> None:
        self.stats["offered"] += 1
        self._link_time(t_s)
        self._release(t_s)
        if self.board.partitioned(t_s):
            self.stats["dropped_partition"] += 1
            return
        if self._active("off", t_s) or self._active("corrections_stale", t_s):
            self.stats["dropped_off"] += 1
            return
        if self._intermittent_off(t_s):
            self.stats["dropped_intermittent"] += 1
            return
        if not self._slow_keeps(t_s):
            self.stats["dropped_slow"] += 1
            return
        data = bytes(payload)
        if self._active("garbage", t_s):
            data = self.rng.integers(0, 256, size=len(data), dtype=np.uint8).tobytes()
            self.stats["garbage"] += 1
        for f in self._active("corrections_corrupt", t_s):
            if self.rng.random() < f.params["probability"] and data:
                data = flip_bits(data, f.params["n_bits"], self.rng)
                self.stats["corrupted"] += 1
                break
        delay = sum(f.params["delay_s"] for kind in ("delayed", "corrections_delayed")
                    for f in self._active(kind, t_s))
        release = max(t_s + self.latency_s + delay, self._fifo_s)  # FIFO: nothing overtakes
        self._fifo_s = release
        if release > t_s:
            if len(self._held) >= self.max_held:
                self.stats["dropped_hold_full"] += 1
                return
            self._seq += 1
            heapq.heappush(self._held, (release, self._seq, data))
            if delay > 0.0:
                self.stats["delayed"] += 1
            return
        self._out(data)

    def tick(self, t_s: float) -> None:
        self._link_time(t_s)
        self._release(t_s)

    def flush(self) -> None:
        while self._held:
            self._out(heapq.heappop(self._held)[2])
        for _, data in self._overtaken:  # nothing left to overtake them
            self._publish(data)
        self._overtaken.clear()

    def _link_time(self, t_s: float) -> None:
        self._dup_t = t_s if self.board.active("duplication", t_s) else None
        self._reorder_t = t_s if self.board.active("reordering", t_s) else None

    @property
    def held(self) -> int:
        return len(self._held) + len(self._overtaken)

    def _out(self, data: bytes) -> None:
        """A frame leaves the link's queue: held back by ``reordering``, else published; each
        frame published overtakes the held ones, which go out once ``depth`` have."""
        if self._reorder_t is not None:
            for f in self._active("reordering", self._reorder_t):
                if (self.rng.random() < f.params["probability"]
                        and len(self._overtaken) < self.max_held):
                    self._overtaken.append([int(f.params["depth"]), data])
                    self.stats["reordered"] += 1
                    return
        self._publish(data)
        if self._overtaken:
            for h in self._overtaken:
                h[0] -= 1
            due = [h for h in self._overtaken if h[0] <= 0]
            self._overtaken = [h for h in self._overtaken if h[0] > 0]
            for _, held in due:
                self._publish(held)

    def _publish(self, data: bytes) -> None:
        self.publisher.put(data)
        self.stats["sent"] += 1
        if self._dup_t is not None:
            for f in self._active("duplication", self._dup_t):
                if self.rng.random() < f.params["probability"]:
                    self.publisher.put(data)
                    self.stats["duplicated"] += 1
                    break

    def _release(self, t: float) -> None:
        while self._held and self._held[0][0] <= t:
            self._out(heapq.heappop(self._held)[2])

    def _intermittent_off(self, t: float) -> bool:
        for f in self._active("intermittent", t):
            on, off = f.params["on_s"], f.params["off_s"]
            if (f.elapsed_s(t) % (on + off)) < off:
                return True
        return False

    def _slow_keeps(self, t: float) -> bool:
        faults = self._active("slow", t)
        if not faults:
            self._slow_epoch = None
            return True
        if t != self._slow_epoch:
            self._slow_epoch = t
            keep = True
            for f in faults:
                n = self._slow_index.get(f.fault_id, 0)
                self._slow_index[f.fault_id] = n + 1
                keep = keep and n % f.params["rate_divisor"] == 0
            self._slow_keep = keep
        return self._slow_keep


class PartitionGate:
    """Receive side of a partition: ``if gate.blocked(t_s): drop the sample`` (counted)."""

    def __init__(self, board: FaultBoard, node: str | None = None) -> None:
        self.board = board
        self.node = node or board.node_name
        self.dropped = 0

    def blocked(self, t_s: float) -> bool:
        if self.board.partitioned(t_s, self.node):
            self.dropped += 1
            return True
        return False


def flip_bits(data: bytes, n_bits: int, rng: np.random.Generator) -> bytes:
    """``n_bits`` distinct bits of ``data`` inverted (positions drawn from ``rng``)."""
    buf = bytearray(data)
    nbits = len(buf) * 8
    for bit in rng.choice(nbits, size=min(n_bits, nbits), replace=False):
        buf[int(bit) // 8] ^= 1 << (int(bit) % 8)
    return bytes(buf)
