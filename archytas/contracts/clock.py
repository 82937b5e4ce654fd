"""Clock contract: how the flight-dynamics node's simulation clock is shared (time model in
docs/architecture.md).

- ``realtime``: the flight node paces truth to the wall clock; acks are ignored.
- ``fast`` (lockstep): the flight node publishes truth for time t only when every registered
  lockstep node has acknowledged ``t - LOCKSTEP_WINDOW_S`` or later, so nothing is dropped and the
  sequence of messages each node sees is fixed by the seed.  Before the first truth sample every
  node publishes ``Ack(node, READY)`` every ``READY_PERIOD_S`` so the flight node knows it is
  subscribed.

Messages are JSON (a few per second per node: not a hot path).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

READY = -1.0  # Ack.sim_time_s before the node has processed any truth
READY_PERIOD_S = 0.1
LOCKSTEP_WINDOW_S = 0.5  # how far truth may lead the slowest node (sim seconds)
ACK_PERIOD_S = 0.05  # nodes ack at least this often in sim time (must stay below any window)
MODES = ("fast", "realtime")
HEARTBEAT_S = 0.5  # wall s: an idle node repeats its last ack this often (acks lost while the
#                    router was down (router_restart) would otherwise stall the bench)

# A process restarted by the launcher (process_kill) is told where the bench is:
# RESUME = the ack it announces instead of READY (the killed process's last ack + the window,
# so the flight node, stalled on the dead process, publishes again); DOWN_UNTIL = the sim time
# until which an emulator stays silent (killed at its last ack, back restart_after_s later: in
# fast mode the outage is counted in sim seconds, as it is in realtime).
ENV_RESUME_SIM_S = "ARCHYTAS_RESUME_SIM_S"
ENV_DOWN_UNTIL_SIM_S = "ARCHYTAS_DOWN_UNTIL_SIM_S"


@dataclass(frozen=True)
class Ack:
    """``frames``: a node that sends on a device wire besides Zenoh (the IMU on CAN) says how
    many frames it had put on that wire when it acked ``sim_time_s``, since the two transports
    do not keep each other's order (measured: at host load ~12 the nav computer took IMU acks
    0.2 s of bench time ahead of frames that were not yet readable on its socket; loopback
    multicast passes the kernel's per-CPU backlog, which its softirq thread may drain late).  A
    consumer applies the ack once it has taken that many frames (``nav_computer.live``).
    Absent (None) for the other nodes."""

    node: str
    sim_time_s: float
    frames: int | None = None

    def encode(self) -> bytes:
        d: dict = {"node": self.node, "sim_time_s": self.sim_time_s}
        if self.frames is not None:
            d["frames"] = self.frames
        return json.dumps(d).encode()

    @classmethod
    def decode(cls, payload: bytes) -> Ack:
        """Raises ValueError / KeyError / TypeError on a malformed ack (the callers count it)."""
        d = json.loads(payload)
        frames = d.get("frames")
        if frames is not None:
            if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
                raise ValueError(f"ack frames must be a count >= 0, not {frames!r}")
        return cls(node=str(d["node"]), sim_time_s=float(d["sim_time_s"]), frames=frames)


@dataclass(frozen=True)
class Done:
    final_sim_time_s: float
    reason: str = "end of scenario"

    def encode(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @classmethod
    def decode(cls, payload: bytes) -> Done:
        d = json.loads(payload)
        return cls(final_sim_time_s=float(d["final_sim_time_s"]), reason=str(d.get("reason", "")))
