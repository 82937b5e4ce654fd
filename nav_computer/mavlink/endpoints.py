"""MAVLink UDP endpoints of the navigation computer, as pymavlink connection strings.

``udpout:HOST:PORT``  sends to HOST:PORT (and reads the replies arriving on the same socket).
``udpin:HOST:PORT``   listens on HOST:PORT (``udp:`` is a synonym, as in pymavlink); every
                      sender becomes a peer and gets the telemetry, so any number of ground
                      stations can connect with no configuration.  A peer silent for
                      ``PEER_TIMEOUT_S`` (wall) stops receiving; at most ``MAX_PEERS`` peers are
                      kept.
``tcpin:HOST:PORT``   a TCP server (ArduPilot SITL's 5760 habit): every connection is a peer
                      until it closes; a byte stream, so each connection has its own parser
                      (``stream = True``); a connection that cannot take ``TCP_BACKLOG_BYTES``
                      more is closed (a GCS that stopped reading).

Addresses are IPv4 literals parsed by ``ipaddress`` (never compared as string prefixes, never
resolved by DNS; ``localhost`` is 127.0.0.1).  A non-loopback address
is refused unless the caller allows it (``allow_remote``): the endpoints a user names explicitly
(scenario ``[nav] mavlink_out``, ``ARCHYTAS_MAVLINK_OUT``, ``--mavlink``) may leave this host;
the bench's defaults never do.

Where the endpoint list comes from (``resolve_endpoints``), first match wins for the user part:
``--mavlink`` arguments, else ``ARCHYTAS_MAVLINK_OUT`` (comma-separated; ``none`` = no user
endpoint), else the scenario's ``[nav] mavlink_out``; then the bench's own monitor
(``udpout:127.0.0.1:$ARCHYTAS_MAVLINK_PORT``) is added when that variable is set and not already
in the list.
"""

from __future__ import annotations

import ipaddress
import socket
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

SOCKET_BUFFER_BYTES = 4 << 20
PEER_TIMEOUT_S = 10.0  # a GCS sends a HEARTBEAT at 1 Hz; ten missed ones end its stream
MAX_PEERS = 16
TCP_BACKLOG_BYTES = 1 << 20
ENV_OUT = "ARCHYTAS_MAVLINK_OUT"
ENV_MONITOR_PORT = "ARCHYTAS_MAVLINK_PORT"


@dataclass(frozen=True)
class EndpointSpec:
    kind: str  # "udpout" | "udpin"
    host: str  # a parsed IPv4 address
    port: int
    text: str  # as the user wrote it

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.host).is_loopback


def _address(host: str, spec: str) -> str:
    """An IPv4 address literal (or ``localhost``); host names are refused rather than resolved
    (no DNS at start-up, and what is checked is what is used)."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        return str(ipaddress.IPv4Address(host))
    except ValueError:
        raise ValueError(f"MAVLink endpoint {spec!r}: {host!r} is not an IPv4 address "
                         "(give the address, e.g. 127.0.0.1)") from None


def parse_endpoint(spec: str, allow_remote: bool = False) -> EndpointSpec:
    """``udpout:`` | ``udpin:`` (``udp:``) | ``tcpin:`` + ``HOST:PORT`` -> EndpointSpec; refuses a
    non-loopback HOST unless ``allow_remote`` (an endpoint the user named)."""
    kind, _, rest = spec.strip().partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "udp":
        kind = "udpin"
    if kind not in ("udpout", "udpin", "tcpin") or not host or not port.isdigit() or not (
            0 < int(port) < 65536):
        raise ValueError(f"MAVLink endpoint {spec!r}: expected udpout:HOST:PORT, "
                         "udpin:HOST:PORT or tcpin:HOST:PORT (PORT 1-65535)")
    ep = EndpointSpec(kind, _address(host, spec), int(port), spec.strip())
    if not allow_remote and not ep.loopback:
        raise ValueError(f"MAVLink endpoint {spec!r} is not on loopback; name it explicitly "
                         f"(scenario [nav] mavlink_out, ${ENV_OUT} or --mavlink) to leave "
                         "this host")
    if kind != "udpout" and ipaddress.ip_address(ep.host).is_unspecified and not allow_remote:
        raise ValueError(f"MAVLink endpoint {spec!r} listens on every interface")
    return ep


def resolve_endpoints(scenario_out: Sequence[str], env: Mapping[str, str],
                      cli: Sequence[str] | None = None) -> list[EndpointSpec]:
    """The endpoint list of a live node (module doc for the precedence); every entry checked."""
    if cli:
        user = list(cli)
    elif ENV_OUT in env:
        raw = env[ENV_OUT].strip()
        user = [] if raw.lower() in ("", "none") else [s for s in raw.split(",") if s.strip()]
    else:
        user = list(scenario_out)
    out = [parse_endpoint(s, allow_remote=True) for s in user]
    if env.get(ENV_MONITOR_PORT):
        mon = parse_endpoint(f"udpout:127.0.0.1:{int(env[ENV_MONITOR_PORT])}")
        if all((e.kind, e.host, e.port) != (mon.kind, mon.host, mon.port) for e in out):
            out.append(mon)
    return out


@dataclass
class Peer:
    addr: tuple[str, int]
    last_heard_s: float  # time.monotonic()
    signed: bool = False  # has sent a message with a valid signature


class UdpEndpoint:
    """One UDP endpoint, non-blocking.  ``peers``: where the telemetry goes (one fixed peer for
    ``udpout``; everyone heard recently for ``udpin``)."""

    stream = False  # datagrams: a frame never spans two

    def __init__(self, spec: str | EndpointSpec, allow_remote: bool = False,
                 clock=time.monotonic):
        ep = spec if isinstance(spec, EndpointSpec) else parse_endpoint(spec, allow_remote)
        self.spec = ep.text
        self.kind = ep.kind
        self._clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.peers: dict[tuple[str, int], Peer] = {}
        self.fixed: tuple[str, int] | None = None
        if self.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((ep.host, ep.port))
        else:
            if ep.loopback:
                self.sock.bind(("127.0.0.1", 0))
            else:  # a peer the user named off this host replies to this socket
                self.sock.bind(("0.0.0.0", 0))  # noqa: S104
            self.fixed = (ep.host, ep.port)
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER_BYTES)
            except OSError:
                pass
        self.sndbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF)
        self.rcvbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.sent = 0
        self.send_errors = 0
        self.unsent = 0  # messages with no peer to go to
        self.peers_dropped = 0  # refused because MAX_PEERS were live

    @property
    def peer(self) -> tuple[str, int] | None:
        """The fixed peer, or the most recently heard one."""
        if self.fixed is not None:
            return self.fixed
        live = self.live_peers()
        return max(live, key=lambda a: self.peers[a].last_heard_s) if live else None

    def live_peers(self) -> list[tuple[str, int]]:
        if self.fixed is not None:
            return [self.fixed]
        now = self._clock()
        return [a for a, p in self.peers.items() if now - p.last_heard_s <= PEER_TIMEOUT_S]

    def heard(self, addr: tuple[str, int], signed: bool) -> None:
        """A valid MAVLink message from ``addr``: (re)start its stream.  A full table makes room
        by forgetting the stalest unsigned peer, never a signed one for an unsigned newcomer."""
        if self.fixed is not None:
            return
        now = self._clock()
        p = self.peers.get(addr)
        if p is None:
            for a in [a for a, q in self.peers.items() if now - q.last_heard_s > PEER_TIMEOUT_S]:
                del self.peers[a]
            if len(self.peers) >= MAX_PEERS:
                victims = [a for a, q in self.peers.items() if not q.signed or signed]
                if not victims:
                    self.peers_dropped += 1
                    return
                del self.peers[min(victims, key=lambda a: self.peers[a].last_heard_s)]
            p = self.peers[addr] = Peer(addr, now)
        p.last_heard_s = now
        p.signed = p.signed or signed

    def send(self, buf: bytes) -> None:
        peers = self.live_peers()
        if not peers:
            self.unsent += 1
            return
        for addr in peers:
            try:
                self.sock.sendto(buf, addr)
                self.sent += 1
            except OSError:  # nobody listening (ICMP refused), buffer full: a GCS may come later
                self.send_errors += 1

    def recv_all(self) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            out.append((data, addr))
        return out

    def report(self) -> dict:
        return {"endpoint": self.spec, "sent": self.sent, "send_errors": self.send_errors,
                "unsent_no_peer": self.unsent, "sndbuf_bytes": self.sndbuf_bytes,
                "rcvbuf_bytes": self.rcvbuf_bytes, "peers": len(self.live_peers()),
                "peers_signed": sum(1 for p in self.peers.values() if p.signed),
                "peers_dropped": self.peers_dropped}

    def close(self) -> None:
        self.sock.close()


class TcpServerEndpoint:
    """``tcpin``: a listening TCP socket; every accepted connection gets the telemetry."""

    stream = True  # a byte stream: frames may span reads (one parser per connection)

    def __init__(self, ep: EndpointSpec):
        self.spec = ep.text
        self.kind = ep.kind
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((ep.host, ep.port))
        self.server.listen(MAX_PEERS)
        self.server.setblocking(False)
        self.conns: dict[tuple[str, int], socket.socket] = {}
        self.pending: dict[tuple[str, int], bytearray] = {}
        self.closed: list[tuple[str, int]] = []  # since the last recv_all (their parsers go)
        self.sent = 0
        self.send_errors = 0
        self.unsent = 0
        self.peers_dropped = 0
        self.slow_closed = 0

    def heard(self, addr: tuple[str, int], signed: bool) -> None:
        """Connections are peers while open; nothing to learn from a message."""

    def live_peers(self) -> list[tuple[str, int]]:
        return list(self.conns)

    def _drop(self, addr: tuple[str, int]) -> None:
        sock = self.conns.pop(addr, None)
        self.pending.pop(addr, None)
        if sock is not None:
            sock.close()
            self.closed.append(addr)

    def send(self, buf: bytes) -> None:
        if not self.conns:
            self.unsent += 1
            return
        for addr, sock in list(self.conns.items()):
            out = self.pending[addr]
            out += buf
            try:
                n = sock.send(out)
                del out[:n]
                self.sent += 1
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                self.send_errors += 1
                self._drop(addr)
                continue
            if len(out) > TCP_BACKLOG_BYTES:
                self.slow_closed += 1
                self._drop(addr)

    def recv_all(self) -> list[tuple[bytes, tuple[str, int]]]:
        while True:
            try:
                sock, addr = self.server.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if len(self.conns) >= MAX_PEERS:
                self.peers_dropped += 1
                sock.close()
                continue
            sock.setblocking(False)
            self.conns[addr] = sock
            self.pending[addr] = bytearray()
        out = []
        for addr, sock in list(self.conns.items()):
            while True:
                try:
                    data = sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:  # closed by the GCS
                    self._drop(addr)
                    break
                out.append((data, addr))
        return out

    def report(self) -> dict:
        return {"endpoint": self.spec, "sent": self.sent, "send_errors": self.send_errors,
                "unsent_no_peer": self.unsent, "peers": len(self.conns),
                "peers_dropped": self.peers_dropped, "slow_closed": self.slow_closed}

    def close(self) -> None:
        for addr in list(self.conns):
            self._drop(addr)
        self.server.close()


def open_endpoint(spec: str | EndpointSpec, allow_remote: bool = False):
    """The endpoint object for a connection string (UDP or TCP server)."""
    ep = spec if isinstance(spec, EndpointSpec) else parse_endpoint(spec, allow_remote)
    if ep.kind == "tcpin":
        return TcpServerEndpoint(ep)
    return UdpEndpoint(ep)
