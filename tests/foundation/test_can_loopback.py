"""The loopback virtual CAN: cross-process, every node sees every frame, never off loopback."""

import socket
import subprocess
import sys
import textwrap

import can
import pytest

from archytas.app.launcher import free_port
from archytas.bus import can_loopback
from archytas.bus.can_bus import open_can_bus, resolve


def _channel():
    return f"239.74.67.9:{free_port(socket.SOCK_DGRAM)}"


def test_datagram_uses_the_socketcan_frame_layout():
    # struct can_frame (linux/can.h): u32 can_id (flags in the top bits), u8 len, 3 pad, 8 data
    msg = can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False,
                      timestamp=1.5)
    buf = can_loopback.pack_datagram(msg, sender_id=7)
    assert buf[12:] == bytes.fromhex("23010000" "03000000" "0102030000000000")
    back, sender = can_loopback.unpack_datagram(buf)
    assert sender == 7 and back.arbitration_id == 0x123 and bytes(back.data) == b"\x01\x02\x03"
    assert back.timestamp == 1.5 and not back.is_extended_id
    ext = can.Message(arbitration_id=0x18FF1234, data=b"", is_extended_id=True)
    assert can_loopback.unpack_datagram(can_loopback.pack_datagram(ext, 1))[0].is_extended_id


def test_two_buses_in_one_process_see_each_other_but_not_themselves():
    ch = _channel()
    a, b = open_can_bus("archytas_loopback", ch), open_can_bus("archytas_loopback", ch)
    try:
        for i in range(50):
            a.send(can.Message(arbitration_id=0x100 + i, data=bytes([i]) * 8, is_extended_id=False))
        got = [b.recv(1.0) for _ in range(50)]
        assert [m.arbitration_id for m in got] == [0x100 + i for i in range(50)]  # order kept
        assert a.recv(0.1) is None  # no own frames unless asked
    finally:
        a.shutdown()
        b.shutdown()


def test_cross_process_delivery_without_loss():
    ch = _channel()
    rx = open_can_bus("archytas_loopback", ch)
    code = textwrap.dedent(f"""
        import can
        from archytas.bus.can_bus import open_can_bus
        bus = open_can_bus("archytas_loopback", {ch!r})
        for i in range(2000):
            bus.send(can.Message(arbitration_id=0x200, data=i.to_bytes(2, "little") * 4,
                                 is_extended_id=False))
        bus.shutdown()
    """)
    try:
        subprocess.run([sys.executable, "-c", code], check=True, timeout=30)
        seen = []
        while (m := rx.recv(0.5)) is not None:
            seen.append(int.from_bytes(bytes(m.data[:2]), "little"))
        assert seen == list(range(2000))
    finally:
        rx.shutdown()


def test_sockets_are_pinned_to_loopback():
    bus = open_can_bus("archytas_loopback", _channel())
    try:
        mif = bus._tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)
        assert socket.inet_ntoa(mif) == "127.0.0.1"
        assert bus._tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
    finally:
        bus.shutdown()


def test_interface_resolution_follows_python_can_conventions(monkeypatch):
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    assert resolve() == ("archytas_loopback", can_loopback.DEFAULT_CHANNEL)
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    assert resolve() == ("socketcan", "vcan0")
    assert resolve("archytas_loopback", "239.1.1.1:5000") == ("archytas_loopback", "239.1.1.1:5000")
    with pytest.raises(ValueError, match="allowed: archytas_loopback, socketcan, virtual"):
        resolve("pcan")
    with pytest.raises(ValueError, match="not a multicast group"):
        can_loopback.parse_channel("10.0.0.1:5000")


def test_python_can_finds_the_backend_by_name():
    bus = can.Bus(interface="archytas_loopback", channel=_channel())
    try:
        assert isinstance(bus, can_loopback.LoopbackCanBus)
    finally:
        bus.shutdown()


def _frames(n, base=0x100):
    return [can.Message(arbitration_id=base + i, data=bytes([i % 256]) * (i % 9),
                        is_extended_id=False, timestamp=1000.0 + i * 0.005) for i in range(n)]


def test_coalesced_datagram_carries_each_frame_byte_for_byte():
    ch = _channel()
    a = open_can_bus("archytas_loopback", ch)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    group, port = can_loopback.parse_channel(ch)
    raw.bind((group, port))
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                   socket.inet_aton(group) + socket.inet_aton("127.0.0.1"))
    raw.settimeout(2.0)
    msgs = _frames(7)
    try:
        with a.coalesce():
            for m in msgs:
                a.send(m)
        buf = raw.recv(4096)
        alone = b"".join(can_loopback.pack_datagram(m, a._sender) for m in msgs)
        assert buf == alone  # one datagram: the seven records send() would have sent
        back = can_loopback.unpack_datagrams(buf)
        assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m, _ in back] == \
            [(m.arbitration_id, bytes(m.data), m.timestamp) for m in msgs]
        assert a.stats()["datagrams_sent"] == 1 and a.stats()["frames_sent"] == 7
        a.send(msgs[0])  # outside the block: one datagram a frame, as before
        assert raw.recv(4096) == can_loopback.pack_datagram(msgs[0], a._sender)
        with pytest.raises(ValueError):
            can_loopback.unpack_datagrams(buf[:-1])
    finally:
        raw.close()
        a.shutdown()


def test_coalesced_frames_are_received_one_by_one_and_stay_pending_until_taken():
    import select

    ch = _channel()
    a, b = open_can_bus("archytas_loopback", ch), open_can_bus("archytas_loopback", ch)
    msgs = _frames(150)  # more than one datagram holds: split at MAX_FRAMES_PER_DATAGRAM
    try:
        with a.coalesce():
            for m in msgs:
                a.send(m)
        assert a.stats()["datagrams_sent"] == 3
        got = []
        for _ in msgs:
            # frames not yet returned keep the socket readable (the nav computer's "pending")
            assert select.select([b.fileno()], [], [], 1.0)[0]
            got.append(b.recv(1.0))
        assert not select.select([b.fileno()], [], [], 0.05)[0]
        assert b.recv(0.05) is None
        assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in got] == \
            [(m.arbitration_id, bytes(m.data), m.timestamp) for m in msgs]
        assert a.recv(0.05) is None  # its own coalesced frames are not returned to the sender
    finally:
        a.shutdown()
        b.shutdown()


def test_malformed_datagrams_are_skipped_whole():
    ch = _channel()
    b = open_can_bus("archytas_loopback", ch)
    group, port = can_loopback.parse_channel(ch)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    good = can_loopback.pack_datagram(_frames(1)[0], 99)
    try:
        too_many = good * (can_loopback.MAX_FRAMES_PER_DATAGRAM + 1)
        for junk in (b"", b"x" * 27, good + b"x", too_many):
            tx.sendto(junk, (group, port))
        tx.sendto(good * 2, (group, port))
        first, second = b.recv(1.0), b.recv(1.0)
        assert first.arbitration_id == second.arbitration_id == 0x100
        assert b.recv(0.05) is None
    finally:
        tx.close()
        b.shutdown()
