"""RTCM 3 frames as MAVLink GPS_RTCM_DATA (id 233), the way autopilots take corrections (PX4's
``gps`` driver and ArduPilot's ``AP_GPS`` inject them into their receiver; QGroundControl and
MAVProxy's ``rtk`` module send them so).

MAVLink common.xml, GPS_RTCM_DATA: ``data`` holds at most 180 bytes; ``flags`` bit 0 = the
message is fragmented, bits 1-2 = the fragment id (0-3, so at most 4 x 180 = 720 bytes), bits 3-7
= a sequence id (5 bits) that tells the fragments of one message from another's.  "The buffer is
considered fully reconstructed when either all 4 fragments are present, or all the fragments
before the first fragment with a non full payload is received": a fragmented message whose length
is a multiple of 180 (and below 720) therefore ends with an empty fragment, else the receiver
would wait for one more.  A frame that fits one message is sent unfragmented (flags bit 0 clear,
the sequence id still set, as QGroundControl does).  RTCM 3 frames are up to 1029 bytes
(RTCM 10403.3, 1023 payload + 6); one above 720 cannot travel this way and is counted, not sent.
"""

from __future__ import annotations

DATA_LEN = 180  # GPS_RTCM_DATA.data
MAX_FRAGMENTS = 4  # 2-bit fragment id
MAX_MESSAGE_LEN = DATA_LEN * MAX_FRAGMENTS
SEQUENCE_MOD = 32  # 5-bit sequence id


class RtcmTooLong(ValueError):
    """An RTCM frame longer than four GPS_RTCM_DATA fragments carry."""


def fragments(frame: bytes, sequence: int) -> list[tuple[int, int, bytes]]:
    """(flags, len, data padded to 180 bytes) of the GPS_RTCM_DATA messages carrying ``frame``
    under sequence id ``sequence`` (taken mod 32)."""
    n = len(frame)
    if n > MAX_MESSAGE_LEN:
        raise RtcmTooLong(f"an RTCM frame of {n} bytes exceeds the {MAX_MESSAGE_LEN} bytes of "
                          f"{MAX_FRAGMENTS} GPS_RTCM_DATA fragments")
    seq_bits = (int(sequence) % SEQUENCE_MOD) << 3
    if n <= DATA_LEN:
        return [(seq_bits, n, frame.ljust(DATA_LEN, b"\0"))]
    out = []
    for fid, k in enumerate(range(0, n, DATA_LEN)):
        part = frame[k:k + DATA_LEN]
        out.append((seq_bits | (fid << 1) | 1, len(part), part.ljust(DATA_LEN, b"\0")))
    if n % DATA_LEN == 0 and len(out) < MAX_FRAGMENTS:
        out.append((seq_bits | (len(out) << 1) | 1, 0, bytes(DATA_LEN)))  # the end marker
    return out
