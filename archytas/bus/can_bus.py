"""Open the bench's CAN bus with python-can's configuration conventions.

Precedence: explicit arguments, then environment (``CAN_INTERFACE``, ``CAN_CHANNEL``, as python-can
reads them), then the default: the loopback virtual CAN (``archytas_loopback``).  On a Linux host
with SocketCAN, ``CAN_INTERFACE=socketcan CAN_CHANNEL=vcan0`` puts the same frames on a real
(virtual) CAN device through ``BenchSocketcanBus`` (python-can's ``SocketcanBus`` plus what a
lockstep bench needs from a kernel socket; docs/architecture.md, "SocketCAN"):

- **Receive buffer sized for the frame rate.**  A raw CAN socket whose queue is full drops the next
  frame silently.  The lockstep bounds the frames a consumer has not taken (the clock leads the
  slowest acknowledged node by ``LOCKSTEP_WINDOW_S``), so the buffer is sized for
  ``RCVBUF_HOLD_S`` of frames at the highest IMU rate (``SO_RCVBUFFORCE`` when the process may,
  else ``SO_RCVBUF`` capped by ``net.core.rmem_max``); the size obtained is reported.
- **Kernel drops counted.**  ``SO_RXQ_OVFL`` puts the socket's drop count on every frame received
  after a drop; ``SO_MEMINFO`` reads it at any time.  ``stats()`` reports both, and a drop is
  written to stderr (the node's log) when it is seen, rate-limited.
- **Frame timestamps on the bench clock.**  The loopback transport carries each frame's timestamp
  (the IMU sample time); SocketCAN stamps the kernel's arrival time.  Received frames are stamped
  with the time of the newest CRC-valid IMU_TIME frame (``SampleClock``), so ``can.log`` is the
  same on both transports; a frame before any IMU_TIME frame keeps the kernel's stamp.
- **Errors never spin.**  The interface going down (``ENETDOWN``, reported once per socket) or any
  other receive error is counted by errno and the call waits out its timeout and returns None; a
  send waits up to ``send_timeout_s`` for room (fast mode must not lose a frame to a full queue)
  and raises ``can.CanOperationError`` (counted) when the link is down.
- **Send-only nodes** (``receive=False``) install an empty kernel filter: nothing queues on a
  socket nobody reads.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import sys
import time

import can
from can.interfaces.socketcan.socketcan import SocketcanBus, dissect_can_frame

from archytas.bus.can_loopback import DEFAULT_CHANNEL, LoopbackCanBus
from archytas.bus.kernel_socket import SO_RXQ_OVFL, set_rcvbuf, socket_drops
from archytas.contracts.clock import ACK_PERIOD_S, LOCKSTEP_WINDOW_S
from archytas.contracts.imu_can import FRAMES_PER_SAMPLE, ID_TIME, US_PER_WEEK, frame_crc

DEFAULT_INTERFACE = "archytas_loopback"
INTERFACES = ("archytas_loopback", "socketcan", "virtual")

SO_TIMESTAMPNS = 35  # asm-generic/socket.h
CAN_RAW_FILTER = 1  # linux/can/raw.h
_CMSG_SPACE = socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)  # timespec + u32 drop count
_TIMESPEC = struct.Struct("@ll")
_U32 = struct.Struct("@I")

MAX_IMU_RATE_HZ = 400.0  # scenario imu.rate_hz is refused above this (archytas.scenario)
# kernel memory per queued classic CAN frame (skb truesize): 766 B measured in the UML 6.1 guest
# (rmem_default 212992 B held 278 frames); rounded up for other kernels and architectures
FRAME_TRUESIZE_BYTES = 1024
# frames a consumer may not have taken: the lockstep window plus two ack periods, four times over
# (a consumer's reader thread may also be descheduled): 2.4 s of frames
RCVBUF_HOLD_S = 4.0 * (LOCKSTEP_WINDOW_S + 2 * ACK_PERIOD_S)
SEND_TIMEOUT_S = 1.0
DROP_REPORT_EVERY_S = 1.0
ERROR_BACKOFF_S = 0.05

# error frames (linux/can/error.h): classes in the identifier, controller state in data[1]
CAN_ERR_CLASSES = {
    0x001: "tx_timeout", 0x002: "lost_arbitration", 0x004: "controller", 0x008: "protocol",
    0x010: "transceiver", 0x020: "no_ack", 0x040: "bus_off", 0x080: "bus_error",
    0x100: "restarted", 0x200: "counters",
}
CAN_ERR_CRTL_STATES = {
    0x01: "rx_overflow", 0x02: "tx_overflow", 0x04: "rx_warning", 0x08: "tx_warning",
    0x10: "rx_passive", 0x20: "tx_passive", 0x40: "active",
}


def resolve(interface: str | None = None, channel: str | None = None) -> tuple[str, str]:
    iface = interface or os.environ.get("CAN_INTERFACE") or DEFAULT_INTERFACE
    if iface not in INTERFACES:
        raise ValueError(f"CAN interface {iface!r} not supported; allowed: {', '.join(INTERFACES)}")
    default_ch = {"archytas_loopback": DEFAULT_CHANNEL, "socketcan": "vcan0", "virtual": "archytas"}
    ch = channel or os.environ.get("CAN_CHANNEL") or default_ch[iface]
    return iface, ch


def open_can_bus(interface: str | None = None, channel: str | None = None,
                 receive: bool = True, **kwargs) -> can.BusABC:
    """The bench's bus (see module doc).  ``receive=False``: a node that only sends."""
    iface, ch = resolve(interface, channel)
    if iface == "archytas_loopback":
        return LoopbackCanBus(channel=ch, receive=receive, **kwargs)
    if iface == "socketcan":
        try:
            return BenchSocketcanBus(channel=ch, receive=receive, **kwargs)
        except OSError as exc:
            raise OSError(exc.errno, f"SocketCAN channel {ch!r}: {exc.strerror or exc} (is the "
                          f"interface up? `ip link add dev {ch} type vcan && ip link set up {ch}`; "
                          f"see the README, 'SocketCAN')") from exc
    return can.Bus(interface=iface, channel=ch, **kwargs)


def can_bus_stats(bus: can.BusABC) -> dict:
    """The bus's own counters (receive buffer, kernel drops, errors); {} for buses without."""
    stats = getattr(bus, "stats", None)
    return stats() if callable(stats) else {}


def rcvbuf_bytes_for(rate_hz: float = MAX_IMU_RATE_HZ, hold_s: float = RCVBUF_HOLD_S,
                     frames_per_sample: int = FRAMES_PER_SAMPLE) -> int:
    """Kernel receive-queue bytes that hold ``hold_s`` of IMU frames at ``rate_hz``."""
    if not (rate_hz > 0 and hold_s > 0):
        raise ValueError(f"rate_hz and hold_s must be positive, got {rate_hz}, {hold_s}")
    return int(math.ceil(rate_hz * frames_per_sample * hold_s)) * FRAME_TRUESIZE_BYTES


def error_frame_classes(msg: can.Message) -> list[str]:
    """Names of the error classes (and controller states) an error frame reports."""
    if not msg.is_error_frame:
        return []
    cid = msg.arbitration_id
    out = [name for bit, name in CAN_ERR_CLASSES.items() if cid & bit]
    if cid & 0x004 and len(msg.data) > 1:
        out += [f"controller_{name}" for bit, name in CAN_ERR_CRTL_STATES.items()
                if msg.data[1] & bit]
    return out


def make_error_frame(*classes: str, controller: tuple[str, ...] = ()) -> can.Message:
    """An error frame as the kernel reports one (for tests and fault injection): class names of
    ``CAN_ERR_CLASSES``, controller states of ``CAN_ERR_CRTL_STATES`` (implies "controller")."""
    by_name = {v: k for k, v in CAN_ERR_CLASSES.items()}
    st_by_name = {v: k for k, v in CAN_ERR_CRTL_STATES.items()}
    unknown = [c for c in classes if c not in by_name] + [s for s in controller
                                                          if s not in st_by_name]
    if unknown:
        raise ValueError(f"unknown error class or state {unknown}; allowed: "
                         f"{sorted(by_name)} / {sorted(st_by_name)}")
    cid = 0
    for c in classes:
        cid |= by_name[c]
    data = bytearray(8)
    if controller:
        cid |= by_name["controller"]
        for s in controller:
            data[1] |= st_by_name[s]
    return can.Message(arbitration_id=cid, is_error_frame=True, is_extended_id=False, dlc=8,
                       data=data)


class SampleClock:
    """The bench clock as the bus shows it: the sample time (GPS s) of the newest CRC-valid
    IMU_TIME frame (week 12 bit at bit 12, time of week in us, 40 bit at bit 24: the DBC).
    The time is rebuilt from whole microseconds, so it is the float the IMU stamped."""

    def __init__(self) -> None:
        self.t_s: float | None = None

    def update(self, msg: can.Message) -> float | None:
        if (msg.arbitration_id == ID_TIME and not msg.is_extended_id and not msg.is_error_frame
                and not msg.is_remote_frame and len(msg.data) == 8
                and frame_crc(ID_TIME, msg.data) == msg.data[0]):
            x = int.from_bytes(msg.data, "little")
            week, tow_us = (x >> 12) & 0xFFF, (x >> 24) & ((1 << 40) - 1)
            self.t_s = (week * US_PER_WEEK + tow_us) / 1e6
        return self.t_s


class BenchSocketcanBus(SocketcanBus):
    """python-can's SocketCAN bus with a sized receive buffer, counted kernel drops, frames on the
    bench clock and errors that never spin (module doc).  Sending is python-can's."""

    def __init__(self, channel: str = "vcan0", receive: bool = True,
                 rcvbuf_bytes: int | None = None, send_timeout_s: float = SEND_TIMEOUT_S,
                 stamp_sample_time: bool = True, **kwargs) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"socketcan channel '{channel}'"
        self.receive = receive
        self.send_timeout_s = float(send_timeout_s)
        self._clock = SampleClock() if stamp_sample_time else None
        sock = self.socket
        self.rcvbuf_wanted = 0
        if receive:
            self.rcvbuf_wanted = rcvbuf_bytes_for() if rcvbuf_bytes is None else int(rcvbuf_bytes)
            self.rcvbuf_bytes = set_rcvbuf(sock, self.rcvbuf_wanted)
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            if self.rcvbuf_bytes < self.rcvbuf_wanted:
                print(f"can bus {channel}: receive buffer {self.rcvbuf_bytes} B < "
                      f"{self.rcvbuf_wanted} B wanted (net.core.rmem_max; run as root or raise "
                      "it): frames may be dropped, and are counted", file=sys.stderr, flush=True)
        else:
            sock.setsockopt(socket.SOL_CAN_RAW, CAN_RAW_FILTER, b"")  # receive nothing
            self.rcvbuf_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.frames_received = 0
        self.error_frames = 0
        self.frames_sent = 0
        self.kernel_drops = 0  # from SO_RXQ_OVFL on received frames
        self.errors: dict[str, int] = {}
        self.link_down_events = 0
        self.link_down = False
        self._last_drop_print = -math.inf

    # ------------------------------------------------------------------ receive

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self.receive:
            time.sleep(0.1 if timeout is None else max(0.0, timeout))
            return None, False
        sock = self.socket
        try:
            ready, _, _ = select.select([sock], [], [], timeout)
            if not ready:
                return None, self._is_filtered
            cf, anc, msg_flags, addr = sock.recvmsg(72, _CMSG_SPACE)
        except (OSError, ValueError) as exc:
            return self._on_error(exc, timeout)
        ts = None
        for level, kind, data in anc:
            if level != socket.SOL_SOCKET:
                continue
            if kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                sec, ns = _TIMESPEC.unpack_from(data)
                ts = sec + ns * 1e-9
            elif kind == SO_RXQ_OVFL and len(data) >= _U32.size:
                self._note_drops(_U32.unpack_from(data)[0])
        can_id, dlc, flags, payload = dissect_can_frame(cf)
        is_ext = bool(can_id & 0x80000000)
        msg = can.Message(
            timestamp=ts or 0.0, channel=self.channel,
            arbitration_id=can_id & (0x1FFFFFFF if is_ext else 0x7FF), is_extended_id=is_ext,
            is_remote_frame=bool(can_id & 0x40000000), is_error_frame=bool(can_id & 0x20000000),
            is_fd=len(cf) == 72, is_rx=not bool(msg_flags & socket.MSG_DONTROUTE),
            bitrate_switch=bool(flags & 0x01), error_state_indicator=bool(flags & 0x02),
            dlc=dlc, data=payload,
        )
        if self._clock is not None:
            t = self._clock.update(msg)
            if t is not None:
                msg.timestamp = t
        self.frames_received += 1
        if msg.is_error_frame:
            self.error_frames += 1
        if self.link_down:
            self.link_down = False  # frames again: the link is back
        return msg, self._is_filtered

    def _on_error(self, exc: Exception, timeout: float | None) -> tuple[None, bool]:
        code = getattr(exc, "errno", None)
        name = errno.errorcode.get(code, "other") if isinstance(code, int) else "other"
        self.errors[name] = self.errors.get(name, 0) + 1
        if code == errno.ENETDOWN and not self.link_down:
            self.link_down = True
            self.link_down_events += 1
            print(f"can bus {self.channel}: interface down (ENETDOWN)", file=sys.stderr,
                  flush=True)
        # never spin on an error: wait out the caller's timeout (python-can's recv loops on None),
        # and at least ERROR_BACKOFF_S even when polled with timeout 0
        time.sleep(0.1 if timeout is None else min(1.0, max(ERROR_BACKOFF_S, timeout)))
        return None, False

    def _note_drops(self, total: int) -> None:
        if total <= self.kernel_drops:
            return
        new = total - self.kernel_drops
        self.kernel_drops = total
        now = time.monotonic()
        if now - self._last_drop_print >= DROP_REPORT_EVERY_S:
            self._last_drop_print = now
            print(f"can bus {self.channel}: kernel dropped {new} frame(s) (receive buffer full; "
                  f"{total} so far)", file=sys.stderr, flush=True)

    # --------------------------------------------------------------------- send

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            super().send(msg, self.send_timeout_s if timeout is None else timeout)
        except can.CanOperationError as exc:
            code = exc.error_code
            name = errno.errorcode.get(code, "tx_other") if isinstance(code, int) else "tx_full"
            key = f"tx_{name}" if not name.startswith("tx_") else name
            self.errors[key] = self.errors.get(key, 0) + 1
            if code == errno.ENETDOWN and not self.link_down:
                self.link_down = True
                self.link_down_events += 1
            raise
        self.frames_sent += 1
        if self.link_down and not self.receive:
            self.link_down = False

    # ------------------------------------------------------------------- report

    def stats(self) -> dict:
        drops = socket_drops(self.socket)
        if drops is not None and drops > self.kernel_drops:
            self.kernel_drops = drops
        return {
            "interface": "socketcan",
            "channel": self.channel,
            "receive": self.receive,
            "rcvbuf_bytes": self.rcvbuf_bytes,
            "rcvbuf_wanted_bytes": self.rcvbuf_wanted,
            "frames_received": self.frames_received,
            "error_frames": self.error_frames,
            "frames_sent": self.frames_sent,
            "kernel_drops": self.kernel_drops,
            "errors": dict(sorted(self.errors.items())),
            "link_down_events": self.link_down_events,
        }

    def shutdown(self) -> None:
        st = self.stats()
        print(f"can bus {self.channel}: received {st['frames_received']}, sent "
              f"{st['frames_sent']}, kernel drops {st['kernel_drops']}, receive buffer "
              f"{st['rcvbuf_bytes']} B, errors {st['errors'] or 'none'}", file=sys.stderr,
              flush=True)
        super().shutdown()
