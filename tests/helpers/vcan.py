"""Where the SocketCAN tier can run: a raw CAN socket bound to vcan0 (``ARCHYTAS_TEST_VCAN``)."""

from __future__ import annotations

import os
import socket

CHANNEL = os.environ.get("ARCHYTAS_TEST_VCAN", "vcan0")


def vcan_available(channel: str = CHANNEL) -> tuple[bool, str]:
    """(usable, why not) for a raw CAN socket bound to ``channel``."""
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError) as exc:
        return False, f"this kernel has no SocketCAN ({exc}); run inside scripts/vcan-uml"
    try:
        s.bind((channel,))
    except OSError as exc:
        return False, (f"no SocketCAN interface {channel!r} ({exc.strerror}); "
                       "run inside scripts/vcan-uml")
    finally:
        s.close()
    return True, ""


SIOCGIFFLAGS, SIOCSIFFLAGS, IFF_UP = 0x8913, 0x8914, 0x1  # <linux/sockios.h>, <net/if.h>


def set_link(channel: str, up: bool) -> None:
    """``ip link set CHANNEL up|down`` as one ioctl (SIOCSIFFLAGS; root or CAP_NET_ADMIN): no
    process to start, so the link changes within a system call of the caller's decision (in the
    one-CPU guest starting ``ip`` takes tens to hundreds of ms, during which the bench runs on)."""
    import fcntl
    import struct

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        req = struct.pack("16sH22x", channel.encode(), 0)
        flags = struct.unpack("16sH22x", fcntl.ioctl(s.fileno(), SIOCGIFFLAGS, req))[1]
        flags = flags | IFF_UP if up else flags & ~IFF_UP
        fcntl.ioctl(s.fileno(), SIOCSIFFLAGS, struct.pack("16sH22x", channel.encode(), flags))
