"""The live navigation computer process (``python -m nav_computer``): ``open_can_bus()`` and a
Zenoh client subscribed to ``keys.ROVER_UBX`` and ``keys.BASE_RTCM3`` (never ``keys.TRUTH``).

``LiveLoop``: the CAN reader thread and the Zenoh callbacks only enqueue into one bounded queue;
one processing loop owns every piece of state (bench/bench_nav_latency.py drives the same class:
IMU-to-MAVLink latency p50 ~0.6 ms, p99 ~3 ms).  Lockstep: acks the sim time of the newest IMU
sample processed (GPS s - scenario start); exits when the flight node said Done and the final
time has been processed.  In lockstep the IMU's acks (its clock while CAN is silent) are merged
into the CAN stream in the IMU's own order (``LiveLoop._imu_ack``; bench_nav_latency runs without
lockstep: a frame is held only after a gap in the IMU stream, never in a steady stream).
"""

from __future__ import annotations

import gc
import math
import os
import queue
import select
import signal
import sys
import threading
import time
from collections import Counter, deque

from archytas.node_loop import STOPPED_BY_SIGNAL
from nav_computer.core import NavComputer
from nav_computer.types import ImuSample

NODE = "nav_computer"

QUEUE_MAX = 100_000
# lockstep: a CAN frame after a gap in the IMU stream waits at most this long (wall s) for the
# IMU's ack of its time, which the IMU sends at most one ack period (20 ms sim) after the frame
# (measured: every hold of the CAN catalogue run released by its ack).  Past it (an IMU that
# stopped acking) the frame goes on, counted ``released_by_timeout``, and no frame is held again
# until the next ack
HOLD_MAX_WALL_S = 2.0
# lockstep: an IMU ack that says more IMU frames have left than have arrived waits for them
# (``contracts.clock.Ack.frames``); when none arrives for this long (wall s) the missing ones
# are taken as lost before this socket (a kernel drop, or sent before this process started),
# counted ``frames_unseen``, and the count rebased.  A frame in the kernel's backlog arrives
# within tens of ms at host load ~12; a wait costs the bench this long only once per loss
FRAMES_WAIT_WALL_S = 0.5
ARRIVALS_KEPT = 8192  # IMU frame arrivals remembered for that count (~3 s at 400 Hz)
STAMP_SLACK_S = 30 * 86400.0  # a frame stamp this far from the scenario's start is off its clock


class LiveLoop:
    """The live node's threading: the CAN reader thread and the GNSS callbacks only enqueue
    (``enqueue``), one processing thread (the caller of ``step``) owns the ``NavComputer``.
    Used by ``main`` and by bench/bench_nav_latency.py (the same code path)."""

    def __init__(self, nc: NavComputer, bus, queue_max: int = QUEUE_MAX,
                 gnss_sources: tuple[str, ...] = (), partition=None):
        self.nc = nc
        # a partition of this node (archytas.faults.zenoh_link.PartitionGate): UBX / RTCM
        # samples dropped while the bench clock is inside the fault; lockstep acks keep flowing
        self.partition = partition
        # applied in push_rover / push_base at the data's measurement time: deterministic in
        # fast mode, where the node's own clock may lag the sources by up to the lockstep window
        nc.partition = partition
        # lockstep: the GNSS sources whose acks cap the horizon (rule 6 of nav_computer.horizon)
        self.gnss_sources = tuple(gnss_sources)
        self._through: dict[str, float] = {}
        self.can_enqueued = 0  # written by the CAN reader thread only
        # IMU frames (by id) that arrived, against the count the IMU's newest ack says it sent
        # (``_frames_short``); written by the CAN reader thread only
        from archytas.contracts.imu_can import FRAME_IDS
        self._imu_ids = frozenset(FRAME_IDS)
        self.imu_frames_in = 0
        self.imu_newest_in_s = -math.inf  # the newest stamp (GPS s) of those frames
        # (stamp, imu_frames_in) of the recent arrivals: how many had arrived up to an ack's time
        self._arrivals: deque[tuple[float, int]] = deque(maxlen=ARRIVALS_KEPT)
        self._arrivals_lock = threading.Lock()  # appended by the reader, read by processing
        # stamps on the bench clock only: on SocketCAN a frame before the first IMU_TIME carries
        # the kernel's wall-clock stamp (BenchSocketcanBus), ~10 years off GPS time
        self._stamp_lo_s = nc.start_gps_s - STAMP_SLACK_S
        self._stamp_hi_s = nc.start_gps_s + STAMP_SLACK_S
        self._ack_frames: int | None = None  # the newest IMU ack's count (its process's own)
        self._ack_frames_gps_s = -math.inf  # ... and its time
        self._frames_offset = 0  # IMU count - frames that can still arrive here
        self._wait_since = 0.0  # wall time the wait for the current shortfall last progressed
        self._wait_have = -1
        self.can_processed = 0  # written by the processing thread only
        self.bus = bus
        self.q: queue.Queue = queue.Queue(maxsize=queue_max)
        self.dropped: Counter[str] = Counter()
        self.item_errors: Counter[str] = Counter()
        self.stop_event = threading.Event()
        self.last_can_wall = time.monotonic()
        self.imu_clock_s = -1.0  # newest imu_can lockstep ack (sim s)
        self.realtime_watchdog = not gnss_sources  # no lockstep: the wall clock drives the watchdog
        # lockstep: the IMU's acks merged into the CAN stream in the IMU's own order (``_clock``)
        self._deferred: deque[float] = deque()  # acks received while frames were pending (sim s)
        self._held: deque = deque()  # CAN frames waiting for the IMU's ack of their time
        self._held_since = 0.0  # wall time the oldest held frame was held
        self._hold_timed_out = False  # no more holds until the next IMU ack
        self.hold: Counter[str] = Counter()  # frames held / released by ack / by timeout
        self._reader = threading.Thread(target=self._can_reader, name="can-reader", daemon=True)

    def enqueue(self, kind: str, payload) -> None:
        try:
            self.q.put((kind, payload), timeout=1.0)
        except queue.Full:
            self.dropped[kind] += 1

    def _can_reader(self) -> None:
        bus = self.bus
        while not self.stop_event.is_set():
            try:
                msg = bus.recv(timeout=0.1)
            except Exception:  # noqa: BLE001 -- a broken frame or a closing bus: keep reading
                continue
            if msg is not None:
                self.arrive(msg)

    def arrive(self, msg) -> None:
        """A CAN frame taken off the bus (the reader thread): counted, then queued."""
        self.can_enqueued += 1  # before the queue: pending from now until processed
        if msg.arbitration_id in self._imu_ids:
            self.imu_frames_in += 1
            ts = msg.timestamp
            if self._stamp_lo_s < ts < self._stamp_hi_s:
                if ts > self.imu_newest_in_s:
                    self.imu_newest_in_s = ts
                with self._arrivals_lock:
                    self._arrivals.append((ts, self.imu_frames_in))
        self.enqueue("can", msg)

    def can_pending(self) -> bool:
        """CAN frames not yet processed, other than those held for an ack (``_clock``): queued,
        still in the bus socket, or sent by the IMU before its newest ack and not yet arrived
        (``_frames_short``).  The IMU's ack can overtake its frames (Zenoh vs the kernel's
        path for CAN and the reader thread); the IMU is judged against that clock only when
        nothing of it is pending, so there is no allowance to tune."""
        if self.can_enqueued != self.can_processed + len(self._held):
            return True
        if self._frames_short():
            return True
        try:
            fd = self.bus.fileno()
        except (AttributeError, NotImplementedError, OSError):
            return False
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def start(self) -> None:
        # everything built so far (modules, scenario, designs) leaves the collector's scans:
        # a full collection then walks only what navigation allocates (a latency measure)
        gc.collect()
        gc.freeze()
        # the CAN reader thread waits at most 1 ms (not CPython's 5 ms) for the GIL while the
        # processing thread computes (a GNSS epoch's fusion takes ~2 ms)
        sys.setswitchinterval(0.001)
        self._reader.start()

    def step(self, timeout: float = 0.05) -> ImuSample | None:
        """Process one queued item (or poll MAVLink when idle); the IMU sample it completed.
        An item whose processing raises is counted by wire and exception (``item_errors``,
        printed once per kind) and dropped: one datagram never ends the process."""
        try:
            kind, payload = self.q.get(timeout=timeout)
        except queue.Empty:
            kind, payload = None, None
        try:
            return self._process(kind, payload)
        except Exception as exc:  # noqa: BLE001 -- counted and reported, navigation goes on
            what = f"{kind}:{type(exc).__name__}"
            if not self.item_errors[what]:
                print(f"nav_computer: {kind} item failed ({what}: {exc}); counted, going on",
                      file=sys.stderr, flush=True)
            self.item_errors[what] += 1
            return None

    def _process(self, kind: str | None, payload) -> ImuSample | None:
        if self.realtime_watchdog:
            if kind == "can":
                self.can_processed += 1
                self.last_can_wall = time.monotonic()
                return self.nc.on_can(payload)
            self._other(kind, payload)
            return None
        s = None
        if kind == "can":
            self.last_can_wall = time.monotonic()
            self._held.append(payload)
        elif kind == "ack" and payload[0] == "imu_can":
            self._imu_ack(payload[1], payload[2] if len(payload) > 2 else None)
        else:
            self._other(kind, payload)
        if self._held:
            s = self._release_held()
        if self._deferred and not self._held and not self.can_pending():
            self._apply_deferred()
        return s

    # ------------------------------------------------------------------ lockstep: the IMU clock
    # The IMU emulator sends its frames, then acks the sim time it has reached: its ack T comes
    # after every frame it sent up to T and before every frame it sends later, and a frame leaves
    # at its sample time or later (a delayed link), so an ack T precedes every frame stamped after
    # T.  The two ride different transports (Zenoh, CAN), so here they are merged back into that
    # order: an ack waits (``_deferred``) while frames are pending and is applied before the
    # first frame stamped after it; a frame after a gap in the IMU stream (where the acks are the
    # clock that ticks MAVLink and the watchdog) waits (``_held``) for the ack of its time, so that
    # every ack before it has been applied.  What cannot be merged from the wires: a delayed
    # frame (stamped before an ack, sent after it) against the acks of its delay.
    def _frames_short(self) -> bool:
        """The IMU's newest ack counts frames that have not arrived: wait for them.  They are
        lost (counted ``frames_unseen``, the count rebased) once a frame stamped after that ack
        has arrived (the IMU sends a frame at its sample time or later, after the acks before
        it, and the CAN path keeps the order), or when none arrives for FRAMES_WAIT_WALL_S."""
        sent = self._ack_frames
        if sent is None:
            return False
        have = self.imu_frames_in
        short = sent - self._frames_offset - have
        if short <= 0:
            self._wait_have = -1
            return False
        if self.imu_newest_in_s > self._ack_frames_gps_s:
            self._settle_ack_frames()
            return False
        now = time.monotonic()
        if self._wait_have < 0:
            self.hold["waits_for_frames"] += 1
        if have != self._wait_have:  # a new wait, or frames arrived: the wait starts again
            self._wait_since, self._wait_have = now, have
            return True
        if now - self._wait_since < FRAMES_WAIT_WALL_S:
            return True
        self.hold["frames_unseen"] += short
        self._frames_offset += short
        self._wait_have = -1
        return False

    def _settle_ack_frames(self) -> None:
        """A frame stamped after the newest ack has arrived: every frame sent before that ack
        has arrived or is lost.  Those that arrived are the ones before the first frame stamped
        after the ack (the later ones must not count against it); the rest are counted."""
        t_ack, before = self._ack_frames_gps_s, self.imu_frames_in
        with self._arrivals_lock:
            if self._arrivals:  # all remembered ones after the ack: those before the oldest
                before = self._arrivals[0][1] - 1
            for ts, n in reversed(self._arrivals):
                if ts <= t_ack:
                    before = n
                    break
        lost = (self._ack_frames or 0) - self._frames_offset - before
        if lost > 0:
            self.hold["frames_unseen"] += lost
            self._frames_offset += lost
        self._wait_have = -1

    def _count_ack_frames(self, sim_t: float, frames: int | None) -> None:
        if frames is None:
            return
        if self._ack_frames is not None and self.imu_newest_in_s > self._ack_frames_gps_s:
            self._settle_ack_frames()  # the previous ack's frames counted before the next's
        last = self._ack_frames
        if last is not None and frames < last:
            # a new IMU process (restarted): its count begins again; what it sent before its
            # first ack here cannot be told from frames in flight, so none is waited for
            self._frames_offset = frames - self.imu_frames_in
            self.hold["imu_count_restarts"] += 1
        self._ack_frames = frames
        self._ack_frames_gps_s = self.nc.start_gps_s + sim_t

    def _imu_ack(self, sim_t: float, frames: int | None = None) -> None:
        # the IMU emulator has sent every frame up to sim_t (``frames`` of them in all): the
        # bench clock for the wire watchdog while the CAN stream is silent
        self._count_ack_frames(sim_t, frames)
        if sim_t < 0.0:
            return
        self.imu_clock_s = max(self.imu_clock_s, sim_t)
        self._hold_timed_out = False
        self._deferred.append(sim_t)  # after the acks before it, always
        if self._held and sim_t < self._frame_sim_s(self._held[0]):
            self._apply_deferred()  # before the held frame (and everything after it)
        elif not self._held and not self.can_pending():
            self._apply_deferred()

    def _apply_deferred(self) -> None:
        while self._deferred:
            self._clock(self._deferred.popleft())

    def _clock(self, sim_t: float) -> None:
        nc = self.nc
        newest = nc.horizon.newest_imu_s
        if newest is None or nc.start_gps_s + sim_t > newest:  # else no news (on_clock)
            nc.on_clock(nc.start_gps_s + sim_t)

    def _frame_sim_s(self, msg) -> float:
        ts = getattr(msg, "timestamp", None)
        if ts is None or not math.isfinite(ts):
            return -math.inf
        return float(ts) - self.nc.start_gps_s

    @property
    def holding(self) -> bool:
        return bool(self._held)

    def flush_held(self) -> None:
        """Process every held frame now (the end of the run)."""
        self._hold_timed_out = True
        self._release_held()

    def _release_held(self) -> ImuSample | None:
        """Process the held frames in order, each after the acks before it; stop at a frame
        after a gap whose ack has not arrived (at most HOLD_MAX_WALL_S, then no hold until the
        next ack)."""
        nc, held, out = self.nc, self._held, None
        gap_s = 1.5 * nc.imu_drv.nominal_dt_s
        while held:
            t = self._frame_sim_s(held[0])
            newest = nc.horizon.newest_imu_s
            if (not self._hold_timed_out and newest is not None and t > self.imu_clock_s
                    and nc.start_gps_s + t - newest > gap_s):
                now = time.monotonic()
                if self._held_since == 0.0:
                    self._held_since = now
                    self.hold["held"] += 1
                if now - self._held_since < HOLD_MAX_WALL_S:
                    return out
                self.hold["released_by_timeout"] += 1
                self._hold_timed_out = True
            elif self._held_since != 0.0:
                self.hold["released_by_ack"] += 1
            self._held_since = 0.0
            while self._deferred and self._deferred[0] < t:
                self._clock(self._deferred.popleft())
            msg = held.popleft()
            self.can_processed += 1
            s = nc.on_can(msg)
            if s is not None:
                out = s
        return out

    def _other(self, kind: str | None, payload) -> None:
        nc = self.nc
        if kind in ("ubx", "rtcm"):
            # lockstep: the bench time its source had reached when it sent it (horizon rule 6)
            src = self._through.get("gps_receiver" if kind == "ubx" else "reference_station")
            sent_after = None if src is None else nc.start_gps_s + src
            if kind == "ubx":
                nc.on_ubx(payload, sent_after)
            else:
                nc.on_rtcm(payload, sent_after)
        elif kind == "ack":
            node, sim_t = payload[0], payload[1]
            if node == "imu_can":  # realtime mode: no IMU ack (the lockstep ones: _imu_ack)
                return None
            if sim_t >= 0.0 and sim_t > self._through.get(node, -1.0):
                self._through[node] = sim_t
                if len(self._through) == len(self.gnss_sources):
                    nc.set_sources_through(nc.start_gps_s + min(self._through.values()))
        elif kind is None and self.realtime_watchdog and nc.horizon.newest_imu_s is not None:
            nc.on_clock(nc.horizon.newest_imu_s + (time.monotonic() - self.last_can_wall))
            nc.poll_mavlink()
        elif nc.mav is not None:
            nc.poll_mavlink()
        return None

    def stop(self) -> None:
        self.stop_event.set()
        self._reader.join(timeout=1.0)


class LiveNode:
    """The process around one ``NavComputer``: its bus connections (CAN, Zenoh), the lockstep
    client, the processing loop and an orderly shutdown that always writes the report."""

    def __init__(self, ctx, args=None) -> None:
        from archytas.bus.can_bus import open_can_bus
        from archytas.bus.zenoh_bus import open_client, reliable_publisher
        from archytas.clock import LockstepClient
        from archytas.contracts import keys
        from archytas.faults import FaultBoard
        from archytas.faults.zenoh_link import PartitionGate
        from archytas.mavlink_security import key_from_env, unsigned_opt_out
        from nav_computer.mavlink.endpoints import resolve_endpoints

        self.ctx = ctx
        sc = ctx.scenario
        self.estimator = getattr(args, "estimator", None) or sc.nav.estimator
        self.endpoints = [e.text for e in resolve_endpoints(
            sc.nav.mavlink_out, os.environ, getattr(args, "mavlink", None))]
        self.restart = int(os.environ.get("ARCHYTAS_RESTART", "0") or 0)
        self.session = open_client(ctx.zenoh_endpoint)
        self._log_pub = reliable_publisher(self.session, f"{keys.LOG}/{NODE}")
        self._fault_pub = reliable_publisher(self.session, keys.FAULT_CMD)
        self.nc = NavComputer(sc, self.estimator, ctx.run_dir, mavlink_endpoints=self.endpoints,
                              event_sink=self._log_event, signing_key=key_from_env(),
                              fault_sink=self._fault_pub.put, restart=self.restart,
                              mavlink_allow_unsigned=unsigned_opt_out())
        self.bus = open_can_bus()
        gnss_sources = ("gps_receiver", "reference_station") if ctx.lockstep else ()
        self.board = FaultBoard(NODE, sc, self.session)  # this node's faults: zenoh partition
        self.loop = LiveLoop(self.nc, self.bus, gnss_sources=gnss_sources,
                             partition=PartitionGate(self.board))
        if gnss_sources:
            self.nc.horizon.through_s = -1.0  # nothing released before the sources said how far
        self.acks_refused: Counter[str] = Counter()
        self.stopped: str | None = None  # why the run ended early (a stop signal)
        self.subs = self._subscribe(gnss_sources + (("imu_can",) if ctx.lockstep else ()))
        self.loop.start()
        # restarted by the launcher (process_kill): the client announces the resume ack it was
        # given (the killed process's last ack on the bus + the window) instead of READY, so the
        # bench, stalled on the dead process, goes on; frames sent while it was dead are lost
        self.client = LockstepClient(self.session, NODE)
        self._acked = self.client.last_acked_s

    def _log_event(self, ev: dict) -> None:
        import json

        try:
            self._log_pub.put(json.dumps(ev).encode())
        except Exception:  # noqa: BLE001 -- a log line must never stop navigation
            pass

    def _subscribe(self, ack_nodes: tuple[str, ...]) -> list:
        import zenoh

        from archytas.contracts import keys
        from archytas.contracts.clock import Ack

        loop = self.loop

        def on_ack(sample) -> None:
            # an ack counts only for the node of its key (the router's ACL lets only that
            # node's login publish there), never for the node its payload names
            node = keys.ack_node(str(sample.key_expr))
            try:
                a = Ack.decode(sample.payload.to_bytes())
            except (ValueError, KeyError, TypeError):
                self.acks_refused["undecodable"] += 1
                return
            if node is None or a.node != node or not math.isfinite(a.sim_time_s):
                self.acks_refused["identity" if a.node != node else "time"] += 1
                return
            loop.enqueue("ack", (node, a.sim_time_s, a.frames))

        def direct(cb):
            # zenoh-python runs a plain Python callback on a thread of its own per subscriber,
            # which loses the order *between* subscribers; called directly on the receiving task
            # instead, a source's ack is enqueued after the frames it published before it
            # (horizon rule 6).  The callbacks only enqueue.
            return zenoh.handlers.Callback(cb, indirect=False)

        declare = self.session.declare_subscriber
        return [
            declare(keys.ROVER_UBX, direct(lambda s: loop.enqueue("ubx", s.payload.to_bytes()))),
            declare(keys.BASE_RTCM3, direct(lambda s: loop.enqueue("rtcm", s.payload.to_bytes()))),
        ] + [declare(keys.ack_key(n), direct(on_ack)) for n in ack_nodes]

    def _ack(self, sim_t: float, force: bool = False) -> None:
        if sim_t <= self._acked and not force:
            return
        self.client.ack(sim_t, force=force)
        self._acked = max(self._acked, self.client.last_acked_s)

    def run(self) -> None:
        """Process until the flight node said Done and the final time has been processed (or
        the CAN stream has been quiet for 3 s after Done)."""
        loop, nc, client = self.loop, self.nc, self.client
        start = nc.start_gps_s
        half_dt = 0.5 / self.ctx.scenario.imu.rate_hz
        while True:
            s = loop.step()
            if s is not None:
                self._ack(s.t_s - start)
            elif self.ctx.lockstep and loop.imu_clock_s > self._acked and not loop.can_pending():
                # every frame the IMU sent up to its ack has been processed (or was lost on a
                # silent bus): ack the IMU's clock, not only sample times, so a delayed CAN link
                # (frames leaving delay_s after their sample time) cannot stall the lockstep
                self._ack(loop.imu_clock_s)
            if client.done.is_set():
                newest = nc.horizon.newest_imu_s
                final = client.final_time_s
                reached = newest is not None and final is not None and (
                    newest - start >= final - half_dt)
                quiet = time.monotonic() - loop.last_can_wall > 3.0
                if (reached and loop.q.empty() and not loop.holding) or quiet:
                    return

    def shutdown(self) -> dict:
        """Drain, ack the final time, write the report, close everything; the report."""
        loop, nc = self.loop, self.nc
        loop.stop_event.set()
        loop.flush_held()
        nc.finish()
        newest = nc.horizon.newest_imu_s
        if newest is not None:
            self._ack(newest - nc.start_gps_s, force=True)
        rep = nc.report()
        from archytas.bus.can_bus import can_bus_stats

        rep["wires"]["can"]["bus"] = can_bus_stats(self.bus)  # receive buffer, kernel drops
        rep["queue_dropped"] = dict(loop.dropped)
        rep["item_errors"] = dict(loop.item_errors)
        rep["imu_ack_merge"] = dict(loop.hold)
        rep["partition_dropped"] = {"gate": loop.partition.dropped, **nc.partition_dropped}
        rep["node_faults"] = self.board.report()
        rep["acks_refused"] = dict(self.acks_refused)
        rep["stopped"] = self.stopped
        self.ctx.write_report(rep)
        nc.close()
        self.board.close()
        for sub in self.subs:
            sub.undeclare()
        self.client.close()
        loop.stop()
        self.bus.shutdown()
        self.session.close()
        return rep


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(ctx, args=None) -> int:
    """Live node: ``python -m nav_computer`` (see ``__main__``).  SIGTERM (how the launcher stops
    a node) ends the run like Ctrl-C: the horizon drained, the CSVs flushed, the report written;
    a second signal during that shutdown is ignored."""
    node = LiveNode(ctx, args)
    print(f"{NODE}: estimator {node.estimator}, MAVLink -> {', '.join(node.endpoints)}"
          f"{f', restart {node.restart}' if node.restart else ''}", flush=True)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        node.run()
    except KeyboardInterrupt:
        node.stopped = STOPPED_BY_SIGNAL
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_IGN)
        rep = node.shutdown()
    late = sum(rep["horizon"]["late"].values())
    print(f"{NODE}: done; {rep['nav_rows']} nav rows, late {late}, "
          f"rtf {rep['real_time_factor']}", flush=True)
    if rep["write_error"]:
        print(f"{NODE}: FAILED to record: {rep['write_error']}", file=sys.stderr, flush=True)
        return 1
    return 0
