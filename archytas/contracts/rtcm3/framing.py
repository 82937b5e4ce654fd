"""RTCM 3 transport layer (RTCM 10403.3 §4): ``0xD3``, 6 reserved zero bits, a 10-bit payload
length, the payload, CRC-24Q (3 bytes) over everything before it; and the MSB-first bit writer
the hand-packed encoders share."""

from __future__ import annotations

PREAMBLE = 0xD3
MAX_PAYLOAD = 1023


def _crc24q_table() -> list[int]:
    poly = 0x1864CFB  # RTCM 10403 §4.2 / Qualcomm CRC-24Q
    table = []
    for i in range(256):
        crc = i << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= poly
        table.append(crc & 0xFFFFFF)
    return table


_CRC_TABLE = _crc24q_table()


def crc24q(data: bytes) -> int:
    crc = 0
    for b in data:
        crc = ((crc << 8) & 0xFFFFFF) ^ _CRC_TABLE[(crc >> 16) ^ b]
    return crc


def frame(payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"RTCM 3 payload too long ({len(payload)} > {MAX_PAYLOAD} bytes)")
    head = bytes((PREAMBLE, (len(payload) >> 8) & 0x03, len(payload) & 0xFF)) + payload
    return head + crc24q(head).to_bytes(3, "big")


def message_type(frame_bytes: bytes) -> int | None:
    """The message number of a frame (no validation), or None."""
    if len(frame_bytes) < 5 or frame_bytes[0] != PREAMBLE:
        return None
    return int.from_bytes(frame_bytes[3:5], "big") >> 4


class BitWriter:
    """Big-endian bit writer (RTCM's bit order: MSB first).  Out-of-range values raise
    ``ValueError`` naming the value and the width."""

    __slots__ = ("v", "n")

    def __init__(self) -> None:
        self.v = 0
        self.n = 0

    def u(self, value: int, width: int) -> None:
        value = int(value)
        if value < 0 or value >= 1 << width:
            raise ValueError(f"value {value} does not fit {width} unsigned bits")
        self.v = (self.v << width) | value
        self.n += width

    def s(self, value: int, width: int) -> None:
        value = int(value)
        lim = 1 << (width - 1)
        if not -lim <= value < lim:
            raise ValueError(f"value {value} does not fit {width} signed bits")
        self.u(value & ((1 << width) - 1), width)

    def text(self, value: str, count_width: int = 8) -> None:
        """A counted ISO 8859-1 string (DF029/DF030, DF227/DF228, ...): the count, then bytes."""
        raw = value.encode("latin-1")
        self.u(len(raw), count_width)
        for ch in raw:
            self.u(ch, 8)

    def to_bytes(self) -> bytes:
        pad = (-self.n) % 8
        return (self.v << pad).to_bytes((self.n + pad) // 8, "big")
