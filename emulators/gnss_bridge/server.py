"""The bridge's transports: the rover's UBX on a TCP server and a pseudo-terminal, the reference
station's RTCM 3 on a TCP server and an NTRIP caster.  One asyncio loop in its own thread; frames
are handed in from any thread (``publish_ubx`` / ``publish_rtcm``, the Zenoh callbacks).

Delivery rule, every consumer alike: whole frames only, in order.  A consumer that does not keep
up (its socket's or the pty's buffer above ``max_buffer_bytes``) loses whole frames, counted per
consumer -- a receiver's transmit buffer overflows the same way -- and never slows the bench or
the other consumers.  A new consumer starts at the next frame.  Consumers' input goes to the
port's ``UbxPort`` (UBX ports: commands answered on that port only) or is read and dropped
(RTCM ports), so nothing a consumer sends can stop the bridge.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import select
import socket
import termios
import threading
import tty
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from emulators.gnss_bridge import ntrip
from emulators.gnss_bridge.commands import UbxPort

BAUDS = {9600: termios.B9600, 19200: termios.B19200, 38400: termios.B38400,
         57600: termios.B57600, 115200: termios.B115200, 230400: termios.B230400,
         460800: termios.B460800, 921600: termios.B921600}


@dataclass(frozen=True)
class BridgeConfig:
    listen_host: str = "127.0.0.1"
    ubx_tcp_port: int | None = 5101  # None: no server; 0: any free port
    rtcm_tcp_port: int | None = 5102
    ntrip_port: int | None = 2101
    mountpoint: str = "ARCHYTAS"
    ntrip_user: str = ""  # "" = no authentication
    ntrip_password: str = ""
    pty_link: str | None = None  # path of a symlink to the pty's slave; None: no pty
    baud: int = 115200
    epoch_interval_ms: int = 1000
    station_lat_deg: float = 0.0
    station_lon_deg: float = 0.0
    # NTRIP sourcetable format-details: the station's messages and their periods [s]
    format_details: str = "1004(1),1005(10),1019"
    max_clients: int = 16  # per server
    max_buffer_bytes: int = 262_144  # per consumer

    def __post_init__(self) -> None:
        if self.baud not in BAUDS:
            raise ValueError(f"baud {self.baud}: allowed {', '.join(map(str, BAUDS))}")
        if not self.mountpoint or not all(c.isalnum() or c in "_-" for c in self.mountpoint):
            raise ValueError(f"mountpoint {self.mountpoint!r}: letters, digits, '_' and '-'")
        for name in ("ubx_tcp_port", "rtcm_tcp_port", "ntrip_port"):
            v = getattr(self, name)
            if v is not None and not 0 <= v <= 65535:
                raise ValueError(f"{name} = {v}: a TCP port 0-65535 (0: any free port)")


@dataclass
class _Consumer:
    name: str
    writer: asyncio.StreamWriter | None
    port: UbxPort | None = None  # UBX consumers: their port configuration
    chunked: bool = False  # NTRIP v2
    frames: int = 0
    dropped: int = 0


@dataclass
class BridgeStats:
    ubx_in: int = 0
    rtcm_in: int = 0
    connections: Counter[str] = field(default_factory=Counter)
    refused: Counter[str] = field(default_factory=Counter)
    dropped_frames: Counter[str] = field(default_factory=Counter)
    commands: Counter[str] = field(default_factory=Counter)
    ntrip_requests: Counter[str] = field(default_factory=Counter)
    pty_frames_unheard: int = 0  # not written: no consumer had the pty open


class GnssBridge:
    def __init__(self, cfg: BridgeConfig):
        self.cfg = cfg
        self.stats = BridgeStats()
        self.addresses: dict[str, str] = {}
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="gnss-bridge", daemon=True)
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._ubx: list[_Consumer] = []
        self._rtcm: list[_Consumer] = []
        self._servers: list[asyncio.base_events.Server] = []
        self._pty: int | None = None  # the master side
        self._pty_poll = select.poll()
        self._pty_reading = False
        self._pty_port: UbxPort | None = None
        self._pty_pending = bytearray()
        self._pty_watch: asyncio.TimerHandle | None = None
        self._link: Path | None = None
        self.mounts = [ntrip.Mountpoint(cfg.mountpoint, "archytas reference station",
                                        cfg.format_details, cfg.station_lat_deg,
                                        cfg.station_lon_deg)]

    # ------------------------------------------------------------------ lifecycle
    def start(self, timeout_s: float = 10.0) -> dict[str, str]:
        """Bind every configured transport; returns {transport: address}.  Raises OSError (a port
        in use, ...) from the loop thread."""
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError(f"gnss bridge: transports not up within {timeout_s} s")
        if self._error is not None:
            raise self._error
        return dict(self.addresses)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._open())
        except BaseException as exc:  # noqa: BLE001 -- handed to start()'s caller
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()
        self._loop.run_until_complete(self._close())
        self._loop.close()

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10)

    async def _open(self) -> None:
        c = self.cfg
        host = c.listen_host
        if c.ubx_tcp_port is not None:
            s = await asyncio.start_server(self._ubx_client, host, c.ubx_tcp_port)
            self._servers.append(s)
            self.addresses["ubx_tcp"] = _addr(s)
        if c.rtcm_tcp_port is not None:
            s = await asyncio.start_server(self._rtcm_client, host, c.rtcm_tcp_port)
            self._servers.append(s)
            self.addresses["rtcm_tcp"] = _addr(s)
        if c.ntrip_port is not None:
            s = await asyncio.start_server(self._ntrip_client, host, c.ntrip_port)
            self._servers.append(s)
            self.addresses["ntrip"] = f"{_addr(s)}/{c.mountpoint}"
        if c.pty_link is not None:
            self._open_pty(Path(c.pty_link))

    def _open_pty(self, link: Path) -> None:
        """A pty whose slave side is the serial port.  The bridge does not keep the slave open:
        the master then reports a hang-up while no consumer has it open, and frames are not
        written (a serial line with nobody listening loses them; written, they would wait in the
        kernel and reach the next consumer stale)."""
        master, slave = os.openpty()
        # raw 8N1 at the configured baud on the slave: bytes pass unchanged (no CR/LF mapping,
        # no echo); the baud is what the line says, a pty does not pace it.  The settings stay
        # with the pty while its master is open.
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[4] = attrs[5] = BAUDS[self.cfg.baud]
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        device = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.is_symlink() or link.exists():
            if not link.is_symlink():
                os.close(master)
                raise FileExistsError(f"pty link {link} exists and is not a symlink")
            link.unlink()
        link.symlink_to(device)
        self._link = link
        self._pty = master
        self._pty_poll.register(master, select.POLLOUT)
        self._pty_port = UbxPort(self.cfg.epoch_interval_ms, self.cfg.baud)
        self._pty_check()
        self.addresses["ubx_pty"] = str(link)
        self.addresses["ubx_pty_device"] = device

    def _pty_open_by_consumer(self) -> bool:
        return not any(ev & select.POLLHUP for _, ev in self._pty_poll.poll(0))

    def _pty_check(self) -> None:
        """Every 0.2 s: read commands while a consumer has the port open; when none has, stop
        reading (the master would be readable with EIO forever) and drop what waits for it."""
        if self._pty is None:
            return
        if self._pty_open_by_consumer():
            if not self._pty_reading:
                self._loop.add_reader(self._pty, self._pty_readable)
                self._pty_reading = True
        else:
            self._pty_hangup()
        self._pty_watch = self._loop.call_later(0.2, self._pty_check)

    def _pty_hangup(self) -> None:
        if self._pty is None:
            return
        if self._pty_reading:
            self._loop.remove_reader(self._pty)
            self._pty_reading = False
        self._loop.remove_writer(self._pty)
        self._pty_pending.clear()
        with contextlib.suppress(OSError):
            termios.tcflush(self._pty, termios.TCIOFLUSH)  # what the last consumer left unread

    async def _close(self) -> None:
        for s in self._servers:
            s.close()
        for cons in self._ubx + self._rtcm:
            if cons.writer is not None:
                cons.writer.close()
        # the consumers' handlers end on their closed connections; wait for them here (not at
        # interpreter exit), cancelling only what does not end in time
        me = asyncio.current_task()
        pending = [t for t in asyncio.all_tasks() if t is not me]
        if pending:
            _, late = await asyncio.wait(pending, timeout=2.0)
            for t in late:
                t.cancel()
        if self._pty is not None:
            if self._pty_watch is not None:
                self._pty_watch.cancel()
            self._pty_hangup()
            with contextlib.suppress(OSError):
                os.close(self._pty)
            self._pty = None
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.unlink()

    # ------------------------------------------------------------------ frames in (any thread)
    def publish_ubx(self, frame: bytes) -> None:
        self._loop.call_soon_threadsafe(self._fan_ubx, bytes(frame))

    def publish_rtcm(self, frame: bytes) -> None:
        self._loop.call_soon_threadsafe(self._fan_rtcm, bytes(frame))

    def _fan_ubx(self, frame: bytes) -> None:
        if not frame:
            return  # an empty sample is no frame (and would end an NTRIP v2 chunked stream)
        self.stats.ubx_in += 1
        for cons in self._ubx:
            if cons.port is not None and cons.port.wants(frame):
                self._send(cons, frame)
        if self._pty is not None and self._pty_port is not None and self._pty_port.wants(frame):
            self._pty_write(frame)

    def _fan_rtcm(self, frame: bytes) -> None:
        if not frame:
            return
        self.stats.rtcm_in += 1
        for cons in self._rtcm:
            self._send(cons, ntrip.chunk(frame) if cons.chunked else frame)

    def _send(self, cons: _Consumer, data: bytes) -> None:
        w = cons.writer
        if w is None or w.is_closing():
            return
        if w.transport.get_write_buffer_size() + len(data) > self.cfg.max_buffer_bytes:
            cons.dropped += 1
            self.stats.dropped_frames[cons.name] += 1
            return
        w.write(data)
        cons.frames += 1

    # ------------------------------------------------------------------ pty
    def _pty_write(self, frame: bytes) -> None:
        if self._pty is None:
            return
        if not self._pty_open_by_consumer():
            self.stats.pty_frames_unheard += 1
            return
        if len(self._pty_pending) + len(frame) > self.cfg.max_buffer_bytes:
            self.stats.dropped_frames["pty"] += 1
            return
        was_empty = not self._pty_pending
        self._pty_pending += frame
        if was_empty:
            self._pty_flush()

    def _pty_flush(self) -> None:
        if self._pty is None:
            return
        try:
            n = os.write(self._pty, self._pty_pending)
            del self._pty_pending[:n]
        except BlockingIOError:
            pass
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self._pty_hangup()  # the consumer closed the port meanwhile
            return
        if self._pty_pending:
            self._loop.add_writer(self._pty, self._pty_writable)

    def _pty_writable(self) -> None:
        if self._pty is None:
            return
        self._loop.remove_writer(self._pty)
        if self._pty_pending:
            self._pty_flush()

    def _pty_readable(self) -> None:
        if self._pty is None or self._pty_port is None:
            return
        try:
            data = os.read(self._pty, 4096)
        except BlockingIOError:
            return
        except OSError:  # EIO: no consumer has the port open any more
            self._pty_hangup()
            return
        for answer in self._pty_port.feed(data):
            self._pty_write(answer)

    # ------------------------------------------------------------------ TCP consumers
    def _admit(self, kind: str, table: list[_Consumer], writer: asyncio.StreamWriter) -> bool:
        if len(table) >= self.cfg.max_clients:
            self.stats.refused[kind] += 1
            writer.close()
            return False
        self.stats.connections[kind] += 1
        _bound_send_buffer(writer, self.cfg.max_buffer_bytes)
        return True

    async def _ubx_client(self, reader: asyncio.StreamReader,
                          writer: asyncio.StreamWriter) -> None:
        if not self._admit("ubx_tcp", self._ubx, writer):
            return
        port = UbxPort(self.cfg.epoch_interval_ms, self.cfg.baud)
        cons = _Consumer(f"ubx_tcp {_peer(writer)}", writer, port)
        self._ubx.append(cons)
        try:
            while data := await reader.read(4096):
                for answer in port.feed(data):
                    self._send(cons, answer)
        except (ConnectionError, OSError):
            pass
        finally:
            self._ubx.remove(cons)
            self.stats.commands.update(port.counts)
            writer.close()

    async def _rtcm_client(self, reader: asyncio.StreamReader,
                           writer: asyncio.StreamWriter) -> None:
        if not self._admit("rtcm_tcp", self._rtcm, writer):
            return
        cons = _Consumer(f"rtcm_tcp {_peer(writer)}", writer)
        self._rtcm.append(cons)
        await self._drain_input(reader, cons, writer)

    async def _drain_input(self, reader: asyncio.StreamReader, cons: _Consumer,
                           writer: asyncio.StreamWriter) -> None:
        try:
            while await reader.read(4096):
                pass  # input on an output-only port: read and dropped
        except (ConnectionError, OSError):
            pass
        finally:
            if cons in self._rtcm:
                self._rtcm.remove(cons)
            writer.close()

    async def _ntrip_client(self, reader: asyncio.StreamReader,
                            writer: asyncio.StreamWriter) -> None:
        version = 1
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10.0)
            req = ntrip.parse_request(head)
            version = req.ntrip_version
            d = ntrip.decide(req, self.mounts, self.cfg.ntrip_user, self.cfg.ntrip_password)
        except ntrip.NtripError as exc:
            self.stats.ntrip_requests[exc.status] += 1
            writer.write(ntrip.head_error(version, exc.status, str(exc)))
            await _close(writer)
            return
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError,
                ConnectionError, OSError):
            self.stats.ntrip_requests["incomplete"] += 1
            await _close(writer)
            return
        self.stats.ntrip_requests[f"v{d.version} {'stream' if d.stream else 'answer'}"] += 1
        writer.write(d.head + d.body)
        if not d.stream:
            await _close(writer)
            return
        if len(self._rtcm) >= self.cfg.max_clients:
            self.stats.refused["ntrip"] += 1
            await _close(writer)
            return
        _bound_send_buffer(writer, self.cfg.max_buffer_bytes)
        cons = _Consumer(f"ntrip {_peer(writer)}", writer, chunked=d.version == 2)
        self._rtcm.append(cons)
        await self._drain_input(reader, cons, writer)

    def consumers(self) -> dict[str, int]:
        """Connected consumers now: UBX TCP clients, RTCM ones (TCP and NTRIP streams)."""
        return {"ubx": len(self._ubx), "rtcm": len(self._rtcm)}

    def report(self) -> dict:
        """Counters (closed UBX connections' commands plus the live ones' and the pty's)."""
        s = self.stats
        commands = Counter(s.commands)
        if self._pty_port is not None:
            commands.update({f"pty {k}": v for k, v in self._pty_port.counts.items()})
        for cons in list(self._ubx):
            if cons.port is not None:
                commands.update(cons.port.counts)
        return {"addresses": dict(self.addresses), "ubx_frames_in": s.ubx_in,
                "rtcm_frames_in": s.rtcm_in, "connections": dict(s.connections),
                "refused": dict(s.refused), "dropped_frames": dict(s.dropped_frames),
                "commands": dict(commands), "ntrip_requests": dict(s.ntrip_requests),
                "pty_frames_unheard": s.pty_frames_unheard}


def _bound_send_buffer(writer: asyncio.StreamWriter, limit: int) -> None:
    """The kernel's send buffer of a consumer's socket at most ``limit`` (Linux doubles it):
    without it loopback TCP autotunes to megabytes, a stalled consumer would later get seconds of
    stale frames, and ``max_buffer_bytes`` would bound only the part held in user space."""
    sock = writer.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, max(4096, limit // 2))


def _addr(server: asyncio.base_events.Server) -> str:
    host, port = server.sockets[0].getsockname()[:2]
    return f"{host}:{port}"


def _peer(writer: asyncio.StreamWriter) -> str:
    peer = writer.get_extra_info("peername")
    return f"{peer[0]}:{peer[1]}" if peer else "?"


async def _close(writer: asyncio.StreamWriter) -> None:
    with contextlib.suppress(ConnectionError, OSError):
        await writer.drain()
    writer.close()
