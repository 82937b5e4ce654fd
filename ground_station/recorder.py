"""Recorder node (``python -m ground_station.recorder``): every wire into the run folder as it
crossed, through the writers of ``archytas.wirelog`` (the same module replay reads with).

A lockstep node: each truth sample is acknowledged after it is written, so the flight node never
runs ahead of the recording.  UBX and RTCM 3 arrive on Zenoh callbacks; CAN frames are read by a
thread from ``archytas.bus.can_bus.open_can_bus()``.  When the clock says Done and truth up to the
final time is written, the recorder drains the other wires until they are quiet for
``DRAIN_QUIET_S`` (bounded by ``DRAIN_MAX_S``), flushes, closes and writes its report.

A restarted recorder appends to the logs (``archytas.wirelog``).  A write that fails (a full
disk) stops the recorder at once with exit code 1 and the reason in its report and on stderr,
so the launcher reports the error instead of waiting on a lockstep stall; SIGTERM and SIGINT stop
it like the end of the run (report written).
"""

from __future__ import annotations

import sys
import threading
import time

from archytas import wirelog
from archytas.bus.can_bus import open_can_bus
from archytas.bus.zenoh_bus import open_client
from archytas.clock import LockstepClient
from archytas.contracts import keys
from archytas.contracts.truth import TruthDecodeError, truth_t_s
from archytas.node import NodeContext, run_node
from archytas.runio import describe_os_error, on_stop_signals

DRAIN_QUIET_S = 0.5
DRAIN_MAX_S = 5.0

_EFF, _RTR, _ERR = 0x80000000, 0x40000000, 0x20000000
_ERR_LINE_ID = f"{0x20000000 | 0x00000080:08X}"  # CAN_ERR_FLAG | CAN_ERR_BUSERROR, as python-can


class CanLog(wirelog.CanLogWriter):
    """``can.log`` as ``wirelog.CanLogWriter`` writes it, plus ``write_records``: frames straight
    from the loopback bus's datagrams (``LoopbackCanBus.recv_records``) into candump -L lines, the
    text python-can's ``CanutilsLogWriter`` writes for them (the tests compare the two on every
    kind of frame), without building two ``can.Message`` objects and a line a frame."""

    def write_records(self, records: list[tuple[float, int, int, bytes]]) -> None:
        w = self._w  # the CanutilsLogWriter: its file and its timestamp floor (the first frame's)
        floor = w.last_timestamp
        if floor is None:
            floor = w.last_timestamp = records[0][0] or 0.0
        ch = self.channel
        if ch.isdigit():
            ch = f"can{ch}"
        lines = []
        for ts, can_id, _dlc, data in records:
            t = ts if ts >= floor else floor
            if can_id & _ERR:
                head, eol = f"({t:f}) {ch} {_ERR_LINE_ID}#", "\n"
            elif can_id & _EFF:
                head, eol = f"({t:f}) {ch} {can_id & 0x1FFFFFFF:08X}#", " R\n"
            else:
                head, eol = f"({t:f}) {ch} {can_id & 0x7FF:03X}#", " R\n"
            lines.append(f"{head}R{eol}" if can_id & _RTR else f"{head}{data.hex().upper()}{eol}")
        w.file.write("".join(lines))
        self.frames += len(records)


class Recorder:
    def __init__(self, ctx: NodeContext, can_bus=None):
        d = ctx.run_dir
        self.truth = wirelog.TruthBinWriter(d / wirelog.TRUTH_BIN)
        self.ubx = wirelog.FrameLogWriter(d / wirelog.ROVER_UBX)
        self.rtcm = wirelog.FrameLogWriter(d / wirelog.BASE_RTCM3)
        self.can = CanLog(d / wirelog.CAN_LOG)
        self._locks = {k: threading.Lock() for k in ("truth", "ubx", "rtcm", "can")}
        self.last_truth_t_s = -1.0
        self.bad_truth = 0
        self.can_max_gap_s = 0.0
        self._last_can_ts: float | None = None
        self.last_activity = time.monotonic()
        self.stop = threading.Event()
        self.bus = can_bus
        self.client: LockstepClient | None = None
        self.write_error: str | None = None  # the first failed write (file and reason)

    def _failed(self, wire: str, exc: OSError) -> None:
        if self.write_error is None:
            self.write_error = f"{wire}: {describe_os_error(exc)}"
            print(f"recorder: ERROR writing {wire} ({self.write_error}); stopping",
                  file=sys.stderr, flush=True)
        self.stop.set()

    def on_truth(self, sample) -> None:
        payload = sample.payload.to_bytes()
        try:
            t = truth_t_s(payload)
        except TruthDecodeError:
            self.bad_truth += 1
            t = None
        with self._locks["truth"]:
            try:
                self.truth.write(payload)
            except OSError as exc:  # not acked: what was not recorded must not be passed
                self._failed(wirelog.TRUTH_BIN, exc)
                return
            if t is not None:
                self.last_truth_t_s = max(self.last_truth_t_s, t)
        self.last_activity = time.monotonic()
        if t is not None and self.client is not None:
            self.client.ack(t)

    def on_ubx(self, sample) -> None:
        with self._locks["ubx"]:
            try:
                self.ubx.write(sample.payload.to_bytes())
            except OSError as exc:
                self._failed(wirelog.ROVER_UBX, exc)
        self.last_activity = time.monotonic()

    def on_rtcm(self, sample) -> None:
        with self._locks["rtcm"]:
            try:
                self.rtcm.write(sample.payload.to_bytes())
            except OSError as exc:
                self._failed(wirelog.BASE_RTCM3, exc)
        self.last_activity = time.monotonic()

    def can_loop(self) -> None:
        if hasattr(self.bus, "recv_records"):
            self._can_loop_records()
            return
        while not self.stop.is_set():
            msg = self.bus.recv(timeout=0.1)
            if msg is None:
                continue
            with self._locks["can"]:
                try:
                    self.can.write(msg)
                except OSError as exc:
                    self._failed(wirelog.CAN_LOG, exc)
            if self._last_can_ts is not None:
                self.can_max_gap_s = max(self.can_max_gap_s, msg.timestamp - self._last_can_ts)
            self._last_can_ts = msg.timestamp
            self.last_activity = time.monotonic()

    def _can_loop_records(self) -> None:
        """The loopback bus: a datagram's frames (a sample's seven in fast mode) at a time."""
        recv = self.bus.recv_records
        while not self.stop.is_set():
            records = recv(timeout=0.1)
            if not records:
                continue
            with self._locks["can"]:
                try:
                    self.can.write_records(records)
                except OSError as exc:
                    self._failed(wirelog.CAN_LOG, exc)
            last = self._last_can_ts
            gap = self.can_max_gap_s
            for ts, *_ in records:
                if last is not None and ts - last > gap:
                    gap = ts - last
                last = ts
            self.can_max_gap_s, self._last_can_ts = gap, last
            self.last_activity = time.monotonic()

    def close(self) -> dict:
        for k, w in (("truth", self.truth), ("ubx", self.ubx), ("rtcm", self.rtcm),
                     ("can", self.can)):
            with self._locks[k]:
                try:
                    w.flush()
                except OSError as exc:
                    self._failed(getattr(w, "path", k).name, exc)
        rep = {
            "wires": {
                "truth": {"file": wirelog.TRUTH_BIN, "samples": self.truth.samples,
                          "bytes": self.truth.bytes, "undecodable": self.bad_truth,
                          "last_t_s": self.last_truth_t_s,
                          "torn_tail_bytes": self.truth.torn_tail_bytes},
                "rover_ubx": {"file": wirelog.ROVER_UBX, "frames": self.ubx.frames,
                              "bytes": self.ubx.bytes, "torn_tail_bytes": self.ubx.torn_tail_bytes},
                "base_rtcm3": {"file": wirelog.BASE_RTCM3, "frames": self.rtcm.frames,
                               "bytes": self.rtcm.bytes,
                               "torn_tail_bytes": self.rtcm.torn_tail_bytes},
                "can": {"file": wirelog.CAN_LOG, "frames": self.can.frames, "bytes": self.can.bytes,
                        "max_timestamp_gap_s": self.can_max_gap_s,
                        "torn_tail_bytes": self.can.torn_tail_bytes},
            }
        }
        for w in (self.truth, self.ubx, self.rtcm, self.can):
            try:
                w.close()
            except OSError as exc:
                self._failed(w.path.name, exc)
        if self.write_error is not None:
            rep["write_error"] = self.write_error
        return rep


class _SourceAcks:
    """The newest lockstep ack of each GNSS source that has acked in this run (READY included):
    ``through(t)`` once every one of them has acknowledged ``t``."""

    SOURCES = ("gps_receiver", "reference_station")

    def __init__(self, session) -> None:
        from archytas.contracts.clock import Ack

        self._acks: dict[str, float] = {}
        self._lock = threading.Lock()

        def on_ack(sample) -> None:
            node = keys.ack_node(str(sample.key_expr))  # identity from the key only
            try:
                a = Ack.decode(sample.payload.to_bytes())
            except (ValueError, KeyError, TypeError):
                return
            if node in self.SOURCES and a.node == node:
                with self._lock:
                    self._acks[node] = max(self._acks.get(node, a.sim_time_s), a.sim_time_s)

        self._subs = [session.declare_subscriber(keys.ack_key(n), on_ack) for n in self.SOURCES]

    def through(self, t_s: float) -> bool:
        with self._lock:
            return all(v >= t_s - 1e-6 for v in self._acks.values())

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def main(ctx: NodeContext) -> int:
    bus = open_can_bus()
    rec = Recorder(ctx, bus)
    session = open_client(ctx.zenoh_endpoint)
    on_stop_signals(rec.stop)
    subs = [session.declare_subscriber(keys.TRUTH, rec.on_truth),
            session.declare_subscriber(keys.ROVER_UBX, rec.on_ubx),
            session.declare_subscriber(keys.BASE_RTCM3, rec.on_rtcm)]
    # the sources' acks heard before this node says READY (the client's thread says it at once,
    # and a source may ack READY the moment it hears it)
    sources = _SourceAcks(session) if ctx.lockstep else None
    client = LockstepClient(session, ctx.node) if ctx.lockstep else None
    rec.client = client
    can_thread = threading.Thread(target=rec.can_loop, name="can-recorder", daemon=True)
    can_thread.start()
    done = client.done if client is not None else threading.Event()
    if client is None:  # realtime: still leave at the end of the scenario
        subs.append(session.declare_subscriber(keys.CLOCK_DONE, lambda s: done.set()))
    try:
        while not rec.stop.is_set():
            if done.is_set():
                final = client.final_time_s if client is not None else None
                if final is None or rec.last_truth_t_s >= final - 1e-9:
                    break
            rec.stop.wait(0.05)
        if client is not None and rec.last_truth_t_s >= 0:
            client.ack(rec.last_truth_t_s, force=True)
        t_end = time.monotonic() + DRAIN_MAX_S
        final = client.final_time_s if client is not None else None
        if final is not None:
            # lockstep: a GNSS source may still be up to the window (0.5 s of sim) behind the
            # final truth; its ack T follows every frame it published up to T (one session,
            # reliable), so wait for each source's ack of the final time, not for a wall-time
            # quiet alone (measured: the last rover epoch lost at host load 16-21)
            while time.monotonic() < t_end and sources is not None and not sources.through(final):
                time.sleep(0.05)
        # drain: the emulators' last frames may still be in flight
        while time.monotonic() < t_end and time.monotonic() - rec.last_activity < DRAIN_QUIET_S:
            time.sleep(0.05)
    finally:
        rec.stop.set()
        can_thread.join(2.0)
        for s in subs:
            s.undeclare()
        if sources is not None:
            sources.close()
        if client is not None:
            client.close()
        rep = rec.close()
        bus.shutdown()
        session.close()
        ctx.write_report(rep)
        w = rep["wires"]
        print(f"recorder: truth {w['truth']['samples']}, ubx {w['rover_ubx']['frames']}, "
              f"rtcm {w['base_rtcm3']['frames']}, can {w['can']['frames']} frames", file=sys.stderr)
    return 1 if rec.write_error is not None else 0


if __name__ == "__main__":
    run_node("recorder", main, "records every wire into the run folder")
