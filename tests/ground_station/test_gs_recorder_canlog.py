"""The recorder's loopback fast path: datagrams -> candump lines without ``can.Message``, the
same can.log as ``wirelog.CanLogWriter`` (python-can's ``CanutilsLogWriter``) writes."""

from __future__ import annotations

import random
import socket

import can

from archytas import wirelog
from archytas.app.launcher import free_port
from archytas.bus import can_loopback
from archytas.bus.can_bus import open_can_bus
from ground_station.recorder import CanLog


def _frames(n: int, seed: int = 3) -> list[can.Message]:
    rng = random.Random(seed)
    out = []
    t = 1_450_000_000.0
    for _ in range(n):
        kind = rng.choice(["std", "std", "ext", "rtr", "ext_rtr", "err"])
        dlc = rng.randint(0, 8)
        ext = kind in ("ext", "ext_rtr")
        t += rng.choice([0.005, 0.0, -0.02, 1e-7, 123.456789])  # decreasing ones too
        out.append(can.Message(
            timestamp=t, arbitration_id=rng.getrandbits(29 if ext else 11), is_extended_id=ext,
            is_remote_frame=kind in ("rtr", "ext_rtr"), is_error_frame=kind == "err", dlc=dlc,
            data=b"" if kind in ("rtr", "ext_rtr") else bytes(rng.getrandbits(8)
                                                              for _ in range(dlc))))
    return out


def _records(msgs: list[can.Message]) -> list[tuple[float, int, int, bytes]]:
    buf = b"".join(can_loopback.pack_datagram(m, 1) for m in msgs)
    return [(ts, cid, min(dlc, 8), data[:min(dlc, 8)])
            for ts, _s, cid, dlc, data in can_loopback._DGRAM.iter_unpack(buf)]


def test_records_give_python_cans_lines_for_every_kind_of_frame(tmp_path):
    msgs = _frames(3000)
    ref = tmp_path / "ref.log"
    with wirelog.CanLogWriter(ref) as w:
        for m, _ in (can_loopback.unpack_datagram(can_loopback.pack_datagram(m, 1))
                     for m in msgs):
            w.write(m)
    fast = tmp_path / "fast.log"
    with CanLog(fast) as w:
        recs = _records(msgs)
        for i in range(0, len(recs), 7):
            w.write_records(recs[i:i + 7])
        assert w.frames == len(msgs)
    assert fast.read_bytes() == ref.read_bytes()
    # mixed with the message path, the timestamp floor (the first frame's) is shared
    mixed = tmp_path / "mixed.log"
    with CanLog(mixed) as w:
        w.write(can_loopback.unpack_datagram(can_loopback.pack_datagram(msgs[0], 1))[0])
        w.write_records(_records(msgs[1:]))
    assert mixed.read_bytes() == ref.read_bytes()


def test_recv_records_takes_the_same_frames_as_recv():
    ch = f"239.74.67.12:{free_port(socket.SOCK_DGRAM)}"
    tx, a, b = (open_can_bus("archytas_loopback", ch) for _ in range(3))
    msgs = _frames(40, seed=8)
    try:
        with tx.coalesce():
            for m in msgs[:30]:
                tx.send(m)
        for m in msgs[30:]:
            tx.send(m)
        by_recv = [a.recv(1.0) for _ in msgs]
        first = b.recv(1.0)  # a datagram begun by recv: recv_records returns the rest of it
        got = [(first.timestamp, first.arbitration_id, bytes(first.data))]
        while recs := b.recv_records(0.2):
            # a remote frame's record carries zero bytes its Message drops (no line shows them)
            got += [(ts, cid & 0x1FFFFFFF, b"" if cid & can_loopback.CAN_RTR_FLAG else data)
                    for ts, cid, _dlc, data in recs]
        assert got == [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in by_recv]
        assert b.stats()["frames_received"] == len(msgs)
        assert tx.recv_records(0.05) == []  # its own frames are not returned
    finally:
        for bus in (tx, a, b):
            bus.shutdown()
