"""A cross-process virtual CAN bus that stays on loopback, as a python-can backend.

python-can's own ``udp_multicast`` joins its group on INADDR_ANY and sends on the default interface
(off-host traffic), so the bench ships this equivalent bound to 127.0.0.1: every bus instance joins
an IPv4 multicast group with ``imr_interface = 127.0.0.1`` and sends with
``IP_MULTICAST_IF = 127.0.0.1`` and TTL 0, so datagrams never leave ``lo``.  Like a real bus every
node sees every frame; a node does not receive its own frames unless ``receive_own_messages``.

Datagram layout (one CAN frame per datagram, little-endian):
``float64 timestamp_s | uint32 sender_id | struct can_frame (16 bytes, Linux SocketCAN layout:
uint32 can_id with EFF/RTR/ERR flags, uint8 len, 3 pad, 8 data)``.  Reusing SocketCAN's frame
layout keeps the two transports byte-identical above the datagram header.

Registered as python-can interface ``archytas_loopback`` (entry point in pyproject.toml);
channel ``"GROUP:PORT"`` (default ``239.74.67.1:43113``).

Receive queue: ``rcvbuf_bytes`` asked with ``SO_RCVBUFFORCE`` when the process may (else
``SO_RCVBUF``, capped by ``net.core.rmem_max``); the kernel's drops on the socket are read with
``SO_MEMINFO`` (``stats()``), as on SocketCAN.  ``receive=False`` (a node that only sends) opens
no receiving socket, so nothing queues where nobody reads.
"""

from __future__ import annotations

import os
import random
import select
import socket
import struct
import time

import can

from archytas.bus.kernel_socket import set_rcvbuf, socket_drops

DEFAULT_CHANNEL = "239.74.67.1:43113"
_HDR = struct.Struct("<dI")
_FRAME = struct.Struct("<IB3x8s")  # struct can_frame
_DGRAM = struct.Struct("<dIIB3x8s")  # header + struct can_frame in one pack (the hot path)
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
DATAGRAM_BYTES = _HDR.size + _FRAME.size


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
    ts, sender = _HDR.unpack_from(buf)
    can_id, dlc, data = _FRAME.unpack_from(buf, _HDR.size)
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
        super().__init__(channel=f"{self.group}:{self.port}", **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._sendto(pack_datagram(msg, self._sender), self._dest)

    def _recv_internal(self, timeout: float | None):
        if self._rx is None:
            time.sleep(0.1 if timeout is None else max(0.0, timeout))
            return None, False
        while True:
            r, _, _ = select.select([self._rx], [], [], timeout)
            if not r:
                return None, False
            buf = self._rx.recv(64)
            try:
                msg, sender = unpack_datagram(buf)
            except ValueError:
                continue  # not one of ours: a CAN controller would flag a form error
            if sender == self._sender and not self._own:
                timeout = 0.0
                continue
            msg.channel = self._channel_name
            self.frames_received += 1
            return msg, False

    def fileno(self) -> int:
        if self._rx is None:
            raise NotImplementedError("a send-only bus has no receiving socket")
        return self._rx.fileno()

    def stats(self) -> dict:
        drops = socket_drops(self._rx) if self._rx is not None else None
        return {"interface": "archytas_loopback", "channel": self._channel_name,
                "receive": self.receive, "rcvbuf_bytes": self.rcvbuf_bytes,
                "frames_received": self.frames_received, "kernel_drops": drops}

    def shutdown(self) -> None:
        super().shutdown()
        if self._rx is not None:
            self._rx.close()
        self._tx.close()

