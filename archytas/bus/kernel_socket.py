"""Kernel socket options the bench's CAN transports share (Linux; asm-generic/socket.h values,
which Python's socket module does not export): the receive queue's size and its drop count."""

from __future__ import annotations

import socket
import struct

SO_RCVBUFFORCE = 33
SO_RXQ_OVFL = 40
SO_MEMINFO = 55
SK_MEMINFO_DROPS = 8  # index in the SO_MEMINFO u32 array (linux/sock_diag.h)


def set_rcvbuf(sock: socket.socket, queue_bytes: int) -> int:
    """Ask for a receive queue of ``queue_bytes`` of kernel accounting (the kernel doubles the
    value set to cover its overhead, so half is asked); returns what it granted
    (``getsockopt(SO_RCVBUF)``).  ``SO_RCVBUFFORCE`` passes ``net.core.rmem_max`` with
    CAP_NET_ADMIN; without it ``SO_RCVBUF`` is capped there."""
    ask = max(1, (int(queue_bytes) + 1) // 2)
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, ask)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, ask)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def socket_drops(sock: socket.socket) -> int | None:
    """The kernel's count of packets dropped on ``sock`` (``SO_MEMINFO``), None if unknown."""
    if sock.fileno() < 0:
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 64)
    except OSError:
        return None
    n = len(raw) // 4
    if n <= SK_MEMINFO_DROPS:
        return None
    return struct.unpack(f"@{n}I", raw[: 4 * n])[SK_MEMINFO_DROPS]
