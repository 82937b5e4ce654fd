"""A ground station as a pymavlink user writes one (``mavutil`` MAVLink 2, no archytas code), and a
navigation computer fed by ``WireSim`` with a listening (``udpin``) endpoint for it to talk to.

    link = GcsLink(tmp_path)              # nav computer on udpin:127.0.0.1:<free port>
    gcs = link.client(255)                # udpout to it; says HEARTBEAT once
    link.fly(2.0)                         # 2 s of wires; every client drained as it goes
    link.got(gcs, "HEARTBEAT")            # what that client received
    ack = link.command(gcs, 512, 242)     # COMMAND_LONG, waits for its COMMAND_ACK
"""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")  # the client speaks MAVLink 2 (pymavlink's switch)
from pymavlink import mavutil  # noqa: E402

from nav_computer.core import NavComputer  # noqa: E402
from nav_computer.output import TangentPlane  # noqa: E402
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GcsLink:
    def __init__(self, tmp_path, key: bytes | None = None, allow_unsigned: bool = False,
                 estimator=None, duration_s: float = 12.0, extra_endpoints=(), fault_sink=None):
        self.port = free_udp_port()
        self.sc = scenario()
        self.sim = WireSim(self.sc)
        pl = TangentPlane(self.sc.origin.lat_rad, self.sc.origin.lon_rad, self.sc.origin.alt_m)
        est = estimator or FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
        self.nc = NavComputer(self.sc, "fake", tmp_path, estimator=est, signing_key=key,
                              fault_sink=fault_sink,
                              mavlink_endpoints=[f"udpin:127.0.0.1:{self.port}",
                                                 *extra_endpoints],
                              mavlink_allow_unsigned=allow_unsigned)
        self.events = self.sim.wires(duration_s)
        self.pos = 0
        self.clients: list = []
        self.received: dict[int, list] = {}
        self.marks: dict[int, int] = {}

    def client(self, sysid: int = 255, hello: bool = True):
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=sysid,
                                       source_component=190)
        self.clients.append(c)
        self.received[id(c)] = []
        if hello:
            m = mavutil.mavlink
            c.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return c

    @property
    def sim_t_s(self) -> float:
        return self.events[self.pos - 1][0] - self.sim.t0 if self.pos else 0.0

    def drain(self) -> None:
        self.nc.mav.poll()
        for c in self.clients:
            while (m := c.recv_match(blocking=False)) is not None:
                if m.get_type() != "BAD_DATA":
                    self.received[id(c)].append(m)

    def fly(self, seconds: float, chunk: int = 200) -> None:
        end = self.sim_t_s + seconds + 1e-9
        stop = self.pos
        while stop < len(self.events) and self.events[stop][0] - self.sim.t0 <= end:
            stop += 1
        while self.pos < stop:
            nxt = min(stop, self.pos + chunk)
            feed(self.nc, self.events[self.pos:nxt])
            self.pos = nxt
            self.drain()
        time.sleep(0.05)
        self.drain()

    def got(self, c, mtype: str) -> list:
        return [m for m in self.received[id(c)] if m.get_type() == mtype]

    def mark(self, c) -> None:
        """``wait_for`` looks at what ``c`` receives from here on (``command`` marks too)."""
        self.marks[id(c)] = len(self.received[id(c)])

    def wait_for(self, c, mtype: str, cond=lambda m: True, timeout_s: float = 3.0):
        """The first ``mtype`` since the last mark that satisfies ``cond`` (None on timeout)."""
        start = self.marks.get(id(c), 0)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.drain()
            for m in self.received[id(c)][start:]:
                if m.get_type() == mtype and cond(m):
                    return m
            time.sleep(0.005)
        return None

    def command(self, c, command: int, *params: float, timeout_s: float = 3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mark(c)
        c.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait_for(c, "COMMAND_ACK", lambda m: m.command == command, timeout_s)

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.nc.close()
