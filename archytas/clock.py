"""Runtime side of the clock contract (contracts/clock.py): the flight node's lockstep gate and
every other node's lockstep client."""

from __future__ import annotations

import math
import os
import threading
import time

import zenoh

from archytas.contracts import keys
from archytas.contracts.clock import (
    ACK_PERIOD_S,
    ENV_DOWN_UNTIL_SIM_S,
    ENV_RESUME_SIM_S,
    HEARTBEAT_S,
    LOCKSTEP_WINDOW_S,
    READY,
    READY_PERIOD_S,
    Ack,
    Done,
)


class LockstepGate:
    """Held by the flight-dynamics node: knows how far every lockstep node has got."""

    def __init__(self, session: zenoh.Session, nodes: list[str],
                 window_s: float = LOCKSTEP_WINDOW_S):
        self.nodes = list(nodes)
        self.window_s = window_s
        self._acks: dict[str, float] = {}
        self._cv = threading.Condition()
        # acks not taken, by reason: "undecodable", "not_finite", "bad_key", "impersonation"
        # (payload names another node than its key)
        self.refused: dict[str, int] = {}
        self._sub = session.declare_subscriber(keys.CLOCK_ACK_ALL, self._on_ack)

    def _refuse(self, reason: str) -> None:
        with self._cv:
            self.refused[reason] = self.refused.get(reason, 0) + 1

    def _on_ack(self, sample: zenoh.Sample) -> None:
        """An ack counts for the node of its key expression (``keys.ack_node``): a node can
        only ever advance its own clock, whatever its payload says."""
        node = keys.ack_node(str(sample.key_expr))
        if node is None:
            self._refuse("bad_key")
            return
        try:
            ack = Ack.decode(sample.payload.to_bytes())
        except (ValueError, KeyError, TypeError):
            self._refuse("undecodable")
            return
        if ack.node != node:
            self._refuse("impersonation")
            return
        if not math.isfinite(ack.sim_time_s):
            self._refuse("not_finite")
            return
        with self._cv:
            if node in self.nodes:
                self._acks[node] = max(self._acks.get(node, READY), ack.sim_time_s)
                self._cv.notify_all()

    def missing(self) -> list[str]:
        with self._cv:
            return [n for n in self.nodes if n not in self._acks]

    def wait_ready(self, timeout_s: float) -> list[str]:
        """Wait until every node has said READY; returns the nodes still missing."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while any(n not in self._acks for n in self.nodes):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
        return self.missing()

    def slowest(self) -> float:
        with self._cv:
            return min((self._acks.get(n, READY) for n in self.nodes), default=float("inf"))

    def wait_until(self, sim_time_s: float, stall_timeout_s: float = 30.0) -> None:
        """Block until every node has acknowledged ``sim_time_s - window``."""
        need = sim_time_s - self.window_s
        deadline = time.monotonic() + stall_timeout_s
        # a READY node counts as having processed t = 0, so the first window of truth can flow
        with self._cv:
            while min((max(self._acks[n], 0.0) if n in self._acks else READY for n in self.nodes),
                      default=need) < need - 1e-6:  # 1 us: acks made from GPS seconds
                left = deadline - time.monotonic()
                if left <= 0:
                    lag = {n: self._acks.get(n, READY) for n in self.nodes}
                    raise TimeoutError(f"lockstep stalled waiting for t={need:.3f}: {lag}")
                self._cv.wait(min(left, 1.0))

    def close(self) -> None:
        self._sub.undeclare()


class LockstepClient:
    """Held by every other node: says READY until the first sample, then acks progress.

    Restarted by the launcher (``process_kill``; env ``ENV_RESUME_SIM_S``), it announces
    that resume time instead of READY: the flight node, stalled on the dead process, goes on.
    An idle client repeats its last ack every ``heartbeat_s`` wall seconds, so acks lost while
    the router was down (``router_restart``) are sent again once the session has reconnected."""

    def __init__(self, session: zenoh.Session, node: str, period_s: float = ACK_PERIOD_S,
                 resume_s: float | None = None, heartbeat_s: float = HEARTBEAT_S):
        self.node = node
        self.period_s = min(float(period_s), ACK_PERIOD_S)
        if resume_s is None:
            resume_s, _ = restart_from_env()
        self.resume_s = resume_s
        self.heartbeat_s = float(heartbeat_s)
        # reliable like the data publishers: Zenoh orders samples of one session only within one
        # reliability channel, and the nav computer relies on a source's ack arriving after the
        # frames that source published before it (nav_computer.horizon rule 6)
        self._pub = session.declare_publisher(
            keys.ack_key(node), congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._last = READY if resume_s is None else float(resume_s)
        self._last_frames: int | None = None  # Ack.frames of the newest ack (a device wire)
        self._last_put_wall = time.monotonic()
        self._lock = threading.Lock()  # the publisher is closed under it (no put after close)
        self._closed = False
        self._started = threading.Event()
        self._stop = threading.Event()
        self.done = threading.Event()
        self.final_time_s: float | None = None
        self._done_sub = session.declare_subscriber(keys.CLOCK_DONE, self._on_done)
        self._ready_thread = threading.Thread(target=self._say_ready, daemon=True)
        self._ready_thread.start()

    @property
    def last_acked_s(self) -> float:
        """The newest time announced (READY before the first, the resume time if restarted)."""
        return self._last

    def _on_done(self, sample: zenoh.Sample) -> None:
        try:
            self.final_time_s = Done.decode(sample.payload.to_bytes()).final_sim_time_s
        except (ValueError, KeyError, TypeError):
            return
        self.done.set()

    def _put(self, t: float | None, frames: int | None = None) -> None:
        """Publish ``t`` (None: the newest acked and its frame count, read under the lock, so
        that the heartbeat thread never puts an older value after a newer one of the node's
        thread)."""
        with self._lock:
            if self._closed:
                return
            if t is None:
                t, frames = self._last, self._last_frames
            self._last_put_wall = time.monotonic()
            try:
                self._pub.put(Ack(self.node, t, frames).encode())
            except zenoh.ZError:  # session closing: the node is ending anyway
                pass

    def _say_ready(self) -> None:
        first = self._last  # READY, or the resume time of a restarted process
        while not self._started.is_set() and not self.done.is_set() and not self._stop.is_set():
            self._put(first)
            self._started.wait(READY_PERIOD_S)
        if self.heartbeat_s <= 0:
            return
        while not self._stop.wait(self.heartbeat_s / 2):
            if time.monotonic() - self._last_put_wall >= self.heartbeat_s:
                self._put(None)  # the node's newest ack, never a newer one

    def ack(self, sim_time_s: float, force: bool = False, frames: int | None = None) -> None:
        """``frames``: how many frames the node has put on its device wire so far
        (``contracts.clock.Ack``)."""
        self._started.set()
        if force or sim_time_s - self._last >= self.period_s - 1e-9:
            with self._lock:
                self._last, self._last_frames = sim_time_s, frames
            self._put(sim_time_s, frames)

    def close(self) -> None:
        self._started.set()
        self._stop.set()
        self._ready_thread.join(timeout=1.0)
        with self._lock:
            self._closed = True
        self._done_sub.undeclare()
        self._pub.undeclare()


def restart_from_env(environ=None) -> tuple[float | None, float | None]:
    """(resume ack, down until) in sim s for a process the launcher restarted, else (None, None)."""
    env = os.environ if environ is None else environ
    out = []
    for var in (ENV_RESUME_SIM_S, ENV_DOWN_UNTIL_SIM_S):
        try:
            out.append(float(env[var]) if env.get(var) else None)
        except ValueError:
            out.append(None)
    return out[0], out[1]
