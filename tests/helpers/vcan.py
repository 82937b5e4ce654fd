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
