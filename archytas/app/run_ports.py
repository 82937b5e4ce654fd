"""Loopback resources of one campaign run, leased so that concurrent runs never share them, even
when they are started by different processes (Dask worker processes, two campaigns at once).

A run needs a Zenoh router port (TCP), a loopback CAN channel (``GROUP:PORT``, UDP multicast) and
a MAVLink port (UDP).  ``lease_run_ports(index)`` picks three ports from a campaign range that
lies below the kernel's ephemeral range (so no client socket of any run -- Zenoh clients connect
from ephemeral ports -- can take one), starting at an offset derived from the run's index, and
for each candidate:

1. takes an exclusive, non-blocking ``flock`` on ``<state dir>/ports/<port>.lock`` and keeps the
   file open for the whole run: any other leaseholder on this machine skips the port; the kernel
   drops the lock when the holder dies, so a killed worker leaks nothing;
2. checks the port is free by binding it (TCP and UDP on 127.0.0.1), so a port held by a process
   that does not take leases is skipped too.

The lease is released (files unlocked) when the run is over (``PortLease.release`` or the
``with`` block).  The CAN multicast group is derived from the index as well; isolation does not
depend on it, since the loopback bus binds ``GROUP:PORT`` and the port is leased.
"""

from __future__ import annotations

import fcntl
import os
import socket
from dataclasses import dataclass
from pathlib import Path

ENV_PORT_RANGE = "ARCHYTAS_CAMPAIGN_PORTS"  # "LO-HI", inclusive
DEFAULT_RANGE = (20000, 31999)
PORTS_PER_RUN = 3


@dataclass(frozen=True)
class RunPorts:
    """What ``archytas.app.launcher.run`` is given for one run."""

    zenoh_port: int
    can_channel: str
    mavlink_port: int


def _ephemeral_range() -> tuple[int, int]:
    try:
        lo, hi = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(lo), int(hi)
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def port_range(env: dict[str, str] | None = None) -> tuple[int, int]:
    """The campaign's port range: ``$ARCHYTAS_CAMPAIGN_PORTS`` ("LO-HI") or 20000-31999; refused
    when it is too small or overlaps the kernel's ephemeral range."""
    env = os.environ if env is None else env
    text = env.get(ENV_PORT_RANGE, "")
    if text:
        try:
            lo_s, hi_s = text.split("-")
            lo, hi = int(lo_s), int(hi_s)
        except ValueError:
            raise ValueError(f"{ENV_PORT_RANGE}={text!r}: expected LO-HI, e.g. 20000-31999") \
                from None
    else:
        lo, hi = DEFAULT_RANGE
    e_lo, e_hi = _ephemeral_range()
    if not (1024 <= lo and hi <= 65535 and hi - lo + 1 >= 2 * PORTS_PER_RUN):
        raise ValueError(f"campaign port range {lo}-{hi}: needs at least {2 * PORTS_PER_RUN} "
                         "ports within 1024-65535")
    if lo <= e_hi and hi >= e_lo:
        raise ValueError(f"campaign port range {lo}-{hi} overlaps the ephemeral range "
                         f"{e_lo}-{e_hi} (/proc/sys/net/ipv4/ip_local_port_range)")
    return lo, hi


def lock_dir() -> Path:
    """``<state dir>/ports`` (the state dir of ``archytas.bus.acl.registry_dir``)."""
    from archytas.bus.acl import registry_dir

    d = registry_dir() / "ports"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _free_on_loopback(port: int) -> bool:
    for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


class PortLease:
    """Three leased ports (see the module docstring); ``ports`` is what the run is given."""

    def __init__(self, index: int, *, folder: Path | None = None,
                 rng: tuple[int, int] | None = None) -> None:
        if index < 0:
            raise ValueError(f"run index {index} must be >= 0")
        self.folder = folder or lock_dir()
        lo, hi = rng or port_range()
        span = hi - lo + 1
        self._files: list[int] = []
        got: list[int] = []
        start = (index * PORTS_PER_RUN) % span
        try:
            for k in range(span):
                p = lo + (start + k) % span
                fd = os.open(self.folder / f"{p}.lock", os.O_RDWR | os.O_CREAT, 0o600)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    os.close(fd)
                    continue
                if not _free_on_loopback(p):
                    fcntl.flock(fd, fcntl.LOCK_UN)
                    os.close(fd)
                    continue
                self._files.append(fd)
                got.append(p)
                if len(got) == PORTS_PER_RUN:
                    break
            else:
                raise RuntimeError(f"no {PORTS_PER_RUN} free ports in {lo}-{hi} "
                                   f"(leases in {self.folder})")
        except BaseException:
            self.release()
            raise
        group = f"239.74.67.{10 + index % 240}"
        self.ports = RunPorts(zenoh_port=got[0], can_channel=f"{group}:{got[1]}",
                              mavlink_port=got[2])

    def release(self) -> None:
        for fd in self._files:
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)
        self._files = []

    def __enter__(self) -> RunPorts:
        return self.ports

    def __exit__(self, *exc: object) -> None:
        self.release()


def lease_run_ports(index: int) -> PortLease:
    return PortLease(index)
