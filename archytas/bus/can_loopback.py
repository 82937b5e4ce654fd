"""A cross-process virtual CAN bus that stays on loopback, as a python-can backend.

python-can's own ``udp_multicast`` joins its group on INADDR_ANY and sends on the default interface
(off-host traffic), so the bench ships this equivalent bound to 127.0.0.1: every bus instance joins
an IPv4 multicast group with ``imr_interface = 127.0.0.1`` and sends with
``IP_MULTICAST_IF = 127.0.0.1`` and TTL 0, so datagrams never leave ``lo``.  Like a real bus every
node sees every frame; a node does not receive its own frames unless ``receive_own_messages``.

Frame record layout (little-endian, 28 bytes):
``float64 timestamp_s | uint32 sender_id | struct can_frame (16 bytes, Linux SocketCAN layout:
uint32 can_id with EFF/RTR/ERR flags, uint8 len, 3 pad, 8 data)``.  Reusing SocketCAN's frame
layout keeps the two transports byte-identical above the record header.  A datagram carries one
record (``send``), or up to ``MAX_FRAMES_PER_DATAGRAM`` records of one sender back to back, each
byte for byte what ``send`` would have sent alone (``coalesce``: the IMU node in fast mode puts
the seven frames of one sample in one datagram, a seventh of the syscalls and kernel wake-ups on
every node of the bus; realtime mode keeps one datagram per frame, with its own timing).

Receiving a coalesced datagram keeps the one-frame-per-datagram view from outside: ``recv``
returns its frames one by one, and the datagram stays in the socket (read with ``MSG_PEEK``)
until its last frame has been returned, so ``select`` on ``fileno()`` says "readable" exactly
while frames are not yet taken (the nav computer judges "CAN pending" that way).

Registered as python-can interface ``archytas_loopback`` (entry point in pyproject.toml);
channel ``"GROUP:PORT"`` (default ``239.74.67.1:43113``).

Receive queue: ``rcvbuf_bytes`` asked with ``SO_RCVBUFFORCE`` when the process may (else
``SO_RCVBUF``, capped by ``net.core.rmem_max``); the kernel's drops on the socket are read with
``SO_MEMINFO`` (``stats()``), as on SocketCAN.  ``receive=False`` (a node that only sends) opens
no receiving socket, so nothing queues where nobody reads.
"""

from __future__ import annotations

import contextlib
import os
import random
import select
import socket
import struct
import time
from collections.abc import Iterator

import can

from archytas.bus.kernel_socket import set_rcvbuf, socket_drops

DEFAULT_CHANNEL = "239.74.67.1:43113"
_HDR = struct.Struct("<dI")
_FRAME = struct.Struct("<IB3x8s")  # struct can_frame
_DGRAM = struct.Struct("<dIIB3x8s")  # header + struct can_frame in one pack (the hot path)
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
DATAGRAM_BYTES = _HDR.size + _FRAME.size  # one frame record
MAX_FRAMES_PER_DATAGRAM = 64  # a coalesced datagram: 1792 bytes at most
MAX_DATAGRAM_BYTES = DATAGRAM_BYTES * MAX_FRAMES_PER_DATAGRAM


def pack_datagram(msg: can.Message, sender_id: int) -> bytes:
    can_id = msg.arbitration_id
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    data = bytes(msg.data)
    if len(data) > 8:
        raise ValueError("classic CAN frames carry at most 8 bytes")
    return _DGRAM.pack(msg.timestamp, sender_id, can_id, msg.dlc, data)  # 8s pads with NULs


def unpack_datagram(buf: bytes) -> tuple[can.Message, int]:
    if len(buf) != DATAGRAM_BYTES:
        raise ValueError(f"datagram must be {DATAGRAM_BYTES} bytes, got {len(buf)}")
    return _unpack_record(buf, 0)


def unpack_datagrams(buf: bytes) -> list[tuple[can.Message, int]]:
    """Every frame record of a (possibly coalesced) datagram, in order."""
    n, rest = divmod(len(buf), DATAGRAM_BYTES)
    if rest or not 0 < n <= MAX_FRAMES_PER_DATAGRAM:
        raise ValueError(f"datagram must be 1 to {MAX_FRAMES_PER_DATAGRAM} records of "
                         f"{DATAGRAM_BYTES} bytes, got {len(buf)} bytes")
    return [_unpack_record(buf, i * DATAGRAM_BYTES) for i in range(n)]


def _unpack_record(buf, offset: int) -> tuple[can.Message, int]:
    ts, sender, can_id, dlc, data = _DGRAM.unpack_from(buf, offset)
    dlc = min(dlc, 8)
    msg = can.Message(
        timestamp=ts,
        arbitration_id=can_id & (0x1FFFFFFF if can_id & CAN_EFF_FLAG else 0x7FF),
        is_extended_id=bool(can_id & CAN_EFF_FLAG),
        is_remote_frame=bool(can_id & CAN_RTR_FLAG),
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        dlc=dlc,
        data=data[:dlc],
    )
    return msg, sender


def parse_channel(channel: str | None) -> tuple[str, int]:
    ch = channel or DEFAULT_CHANNEL
    group, _, port = ch.rpartition(":")
    try:
        packed = socket.inet_aton(group)
    except OSError as exc:
        raise ValueError(f"CAN channel {ch!r}: expected IPv4-multicast GROUP:PORT") from exc
    if not (224 <= packed[0] <= 239):
        raise ValueError(f"CAN channel {ch!r}: {group} is not a multicast group")
    return group, int(port)


class LoopbackCanBus(can.BusABC):
    """python-can bus over loopback-only IPv4 multicast (see module docstring)."""

    def __init__(self, channel: str | None = None, receive_own_messages: bool = False,
                 rcvbuf_bytes: int = 8 << 20, receive: bool = True, **kwargs) -> None:
        self.group, self.port = parse_channel(channel)
        self.channel_info = f"archytas loopback CAN {self.group}:{self.port} on lo"
        self._own = receive_own_messages
        self._sender = (os.getpid() << 12 ^ random.getrandbits(32)) & 0xFFFFFFFF
        lo = socket.inet_aton("127.0.0.1")
        self.receive = receive
        self.frames_received = 0
        self.rcvbuf_bytes = 0
        rx: socket.socket | None = None
        if receive:
            rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
            rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self.rcvbuf_bytes = set_rcvbuf(rx, rcvbuf_bytes)
            rx.bind((self.group, self.port))
            rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                          socket.inet_aton(self.group) + lo)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        tx.bind(("127.0.0.1", 0))  # its reply port listens on lo only, not 0.0.0.0
        self._rx, self._tx = rx, tx
        self._sendto = tx.sendto
        self._dest = (self.group, self.port)
        self._channel_name = f"{self.group}:{self.port}"
        self._batch: list[bytes] | None = None  # records held by ``coalesce``
        self.datagrams_sent = 0
        self.frames_sent = 0
        # the datagram at the head of the socket (peeked, not consumed) and its next record
        self._head: bytes = b""
        self._head_at = 0
        super().__init__(channel=f"{self.group}:{self.port}", **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        rec = pack_datagram(msg, self._sender)
        if self._batch is not None:
            self._batch.append(rec)
            return
        self._sendto(rec, self._dest)
        self.datagrams_sent += 1
        self.frames_sent += 1

    @contextlib.contextmanager
    def coalesce(self) -> Iterator[None]:
        """Frames ``send`` inside the block leave together when it ends, in order, up to
        ``MAX_FRAMES_PER_DATAGRAM`` a datagram, each record byte for byte what ``send`` sends
        alone (also when the block raises: what was sent is sent).  Not nestable."""
        if self._batch is not None:
            raise RuntimeError("coalesce() is not nestable")
        self._batch = batch = []
        try:
            yield
        finally:
            self._batch = None
            for i in range(0, len(batch), MAX_FRAMES_PER_DATAGRAM):
                part = batch[i:i + MAX_FRAMES_PER_DATAGRAM]
                self._sendto(b"".join(part), self._dest)
                self.datagrams_sent += 1
                self.frames_sent += len(part)

    def _recv_internal(self, timeout: float | None):
        rx = self._rx
        if rx is None:
            time.sleep(0.1 if timeout is None else max(0.0, timeout))
            return None, False
        while True:
            head = self._head
            if not head:
                r, _, _ = select.select([rx], [], [], timeout)
                if not r:
                    return None, False
                # peek: the datagram stays queued (fileno() readable) until its last frame is
                # returned; MAX_DATAGRAM_BYTES + 1 tells an oversized datagram from a full one
                head = rx.recv(MAX_DATAGRAM_BYTES + 1, socket.MSG_PEEK)
                n, rest = divmod(len(head), DATAGRAM_BYTES)
                if rest or not 0 < n <= MAX_FRAMES_PER_DATAGRAM:
                    rx.recv(1)  # not one of ours: a CAN controller would flag a form error
                    timeout = 0.0
                    continue
                if _HDR.unpack_from(head)[1] == self._sender and not self._own:
                    rx.recv(1)  # our own frames (one sender a datagram)
                    timeout = 0.0
                    continue
                self._head, self._head_at = head, 0
            at = self._head_at
            msg, _ = _unpack_record(head, at)
            at += DATAGRAM_BYTES
            if at >= len(head):
                self._head, self._head_at = b"", 0
                rx.recv(1)  # the last frame of the datagram: consume it now
            else:
                self._head_at = at
            msg.channel = self._channel_name
            self.frames_received += 1
            return msg, False

    def recv_records(self, timeout: float | None = None) -> list[tuple[float, int, int, bytes]]:
        """A consumer that takes whole datagrams (the recorder): the frames of the next datagram
        (or what is left of one ``recv`` began) as ``(timestamp_s, can_id with the EFF/RTR/ERR
        flags, dlc, data[:dlc])``, no ``can.Message`` built; [] when nothing came within
        ``timeout``.  The same frames, in the same order, as ``recv`` would return; python-can's
        software filters are not applied (set none on a bus read this way)."""
        rx = self._rx
        if rx is None:
            time.sleep(0.1 if timeout is None else max(0.0, timeout))
            return []
        while True:
            head, at = self._head, self._head_at
            if not head:
                r, _, _ = select.select([rx], [], [], timeout)
                if not r:
                    return []
                head, at = rx.recv(MAX_DATAGRAM_BYTES + 1), 0
                n, rest = divmod(len(head), DATAGRAM_BYTES)
                if (rest or not 0 < n <= MAX_FRAMES_PER_DATAGRAM
                        or (_HDR.unpack_from(head)[1] == self._sender and not self._own)):
                    timeout = 0.0
                    continue
            else:
                self._head, self._head_at = b"", 0
                rx.recv(1)  # consume the datagram recv() had begun
            out = []
            for ts, _sender, can_id, dlc, data in _DGRAM.iter_unpack(head[at:]):
                dlc = min(dlc, 8)
                out.append((ts, can_id, dlc, data[:dlc]))
            self.frames_received += len(out)
            return out

    def fileno(self) -> int:
        if self._rx is None:
            raise NotImplementedError("a send-only bus has no receiving socket")
        return self._rx.fileno()

    def stats(self) -> dict:
        drops = socket_drops(self._rx) if self._rx is not None else None
        return {"interface": "archytas_loopback", "channel": self._channel_name,
                "receive": self.receive, "rcvbuf_bytes": self.rcvbuf_bytes,
                "frames_received": self.frames_received, "frames_sent": self.frames_sent,
                "datagrams_sent": self.datagrams_sent, "kernel_drops": drops}

    def shutdown(self) -> None:
        super().shutdown()
        if self._rx is not None:
            self._rx.close()
        self._tx.close()

