"""CAN bus load: the exact bit length of a classic CAN 2.0A frame with stuffing (ISO 11898-1), the
worst case (Davis et al. 2007) and the load of the IMU's frames at a rate."""

from __future__ import annotations

import re

from archytas.contracts.imu_can.contract import BITRATE_BPS, FRAMES_PER_SAMPLE


def _crc15_table() -> tuple[int, ...]:
    t = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4599) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        t.append(crc)
    return tuple(t)


_CRC15_TABLE = _crc15_table()


_RUNS = re.compile(r"0+|1+")


def _crc15(value: int, n_bits: int) -> int:
    """CAN's CRC-15 (poly 0x4599, init 0) of the n_bits-bit stream ``value`` (MSB first).  Init 0:
    leading zero bits leave the register 0, so the stream is zero-padded to whole bytes."""
    n_bytes = (n_bits + 7) // 8
    crc = 0
    t = _CRC15_TABLE
    for b in value.to_bytes(n_bytes, "big"):
        crc = ((crc << 8) & 0x7FFF) ^ t[((crc >> 7) ^ b) & 0xFF]
    return crc


def can_frame_bits(arbitration_id: int, data: bytes | bytearray) -> int:
    """Exact length on the wire of a classic CAN 2.0A data frame, stuff bits and the 3-bit
    intermission included (ISO 11898-1: stuffing from SOF to the end of the CRC sequence)."""
    dlc = len(data)
    # SOF (0), 11-bit id, RTR IDE r0 (000), DLC, data: one integer, MSB first
    n = 1 + 11 + 3 + 4 + 8 * dlc
    v = (((arbitration_id & 0x7FF) << 7) | (dlc & 0xF))
    v = (v << (8 * dlc)) | int.from_bytes(bytes(data), "big") if dlc else v
    v = (v << 15) | _crc15(v, n)
    n += 15
    # stuffing: after five equal bits a complement bit, which itself starts the next run
    stuffed, carry = 0, 0  # carry: a stuff bit of the next run's value precedes it
    for m in _RUNS.finditer(format(v, f"0{n}b")):
        k = stuffed_in = (m.end() - m.start() + carry) // 5
        stuffed += stuffed_in
        carry = 1 if k and (m.end() - m.start() + carry) % 5 == 0 else 0
    # + CRC delimiter, ACK slot, ACK delimiter, EOF (7), intermission (3)
    return n + stuffed + 1 + 1 + 1 + 7 + 3


WORST_CASE_FRAME_BITS = 135  # 8 data bytes, 11-bit id, worst-case stuffing (Davis et al. 2007)


def bus_load(rate_hz: float, mean_frame_bits: float = WORST_CASE_FRAME_BITS,
             bitrate_bps: int = BITRATE_BPS) -> float:
    """Fraction of the bus the IMU occupies at ``rate_hz`` samples/s."""
    return rate_hz * FRAMES_PER_SAMPLE * mean_frame_bits / bitrate_bps
