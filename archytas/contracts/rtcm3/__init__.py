"""RTCM 3 codec (RTCM 10403.3), shared by the reference-station emulator and the nav computer.

Messages (one frame per Zenoh sample on ``keys.BASE_RTCM3``):

| type | content | module |
| --- | --- | --- |
| 1005 / 1006 | reference station ARP, ECEF (0.1 mm); 1006 with antenna height | ``station`` |
| 1033 | receiver and antenna descriptors | ``station`` |
| 1019 | GPS broadcast ephemeris, one satellite | ``legacy`` |
| 1004 | extended L1&L2 GPS RTK observables (L1 part) | ``legacy`` |
| 1074 / 1077 | GPS MSM4 / MSM7, L1 C/A (signal ID 2) | ``msm`` |

Which of them the station sends, and how often, is the reference station's business
(``emulators.reference_station``, the scenario's ``[reference_station] observations``).

Frames: ``0xD3``, 6 reserved zero bits, 10-bit length, payload, CRC-24Q (3 bytes).  pyrtcm 1.2 can
only parse, so frames are built here bit by bit; golden vectors in ``tests/gnss`` and
``tests/rtk_wire`` prove pyrtcm parses them to the same values.  Decoding uses pyrtcm
(``RTCMReader.parse``) and maps its fields to the frozen dataclasses of ``messages``: a 1074 /
1077 gives the same ``RtcmObservations`` as a 1004 (``msg_type`` says which it was).
``RtcmDecoder.feed`` never raises: every rejected frame is counted by reason in ``.rejected``.
"""

from __future__ import annotations

from collections.abc import Sequence

from archytas.contracts.rtcm3.decoder import RtcmDecoder
from archytas.contracts.rtcm3.framing import PREAMBLE, BitWriter, crc24q, frame, message_type
from archytas.contracts.rtcm3.legacy import (
    CNR_LSB_DBHZ,
    LIGHT_MS_M,
    PHASE_LSB_M,
    PHASE_ROLLOVER_M,
    PR_LSB_M,
    encode_1004,
    encode_1019,
    lock_indicator,
    lock_time_min_s,
)
from archytas.contracts.rtcm3.messages import (
    GpsEphemerisMsg,
    RtcmMessage,
    RtcmObservations,
    RtcmSatObs,
    StationDescriptor,
    StationPosition,
)
from archytas.contracts.rtcm3.msm import (
    GPS_L1CA_SIGNAL_ID,
    MSM_GPS_TYPES,
    encode_1074,
    encode_1077,
    encode_msm,
    msm4_lock_indicator,
    msm4_lock_time_min_ms,
    msm7_lock_indicator,
    msm7_lock_time_min_ms,
)
from archytas.contracts.rtcm3.station import encode_1005, encode_1006, encode_1033
from archytas.gnss.ephemeris import Ephemeris

_Bits = BitWriter  # the name the single-module codec had


def encode(msg: RtcmMessage | Ephemeris) -> bytes:
    """The frame of a message: 1005 or 1006 (a position with an antenna height), 1033, 1004 or
    its ``msg_type``'s MSM, 1019."""
    if isinstance(msg, StationPosition):
        return encode_1005(msg) if msg.antenna_height_m is None else encode_1006(msg)
    if isinstance(msg, StationDescriptor):
        return encode_1033(msg)
    if isinstance(msg, RtcmObservations):
        return encode_1004(msg) if msg.msg_type == 1004 else encode_msm(msg, msg.msg_type)
    if isinstance(msg, (GpsEphemerisMsg, Ephemeris)):
        return encode_1019(msg)
    raise TypeError(f"cannot encode {type(msg).__name__} as RTCM 3")


def observations_from(station_id: int, tow_s: float,
                      sats: Sequence[RtcmSatObs]) -> RtcmObservations:
    return RtcmObservations(station_id, tow_s, tuple(sats))


__all__ = [
    "CNR_LSB_DBHZ", "GPS_L1CA_SIGNAL_ID", "LIGHT_MS_M", "MSM_GPS_TYPES", "PHASE_LSB_M",
    "PHASE_ROLLOVER_M", "PREAMBLE", "PR_LSB_M", "BitWriter", "GpsEphemerisMsg", "RtcmDecoder",
    "RtcmMessage", "RtcmObservations", "RtcmSatObs", "StationDescriptor", "StationPosition",
    "crc24q", "encode", "encode_1004", "encode_1005", "encode_1006", "encode_1019",
    "encode_1033", "encode_1074", "encode_1077", "encode_msm", "frame", "lock_indicator",
    "lock_time_min_s", "message_type", "msm4_lock_indicator", "msm4_lock_time_min_ms",
    "msm7_lock_indicator", "msm7_lock_time_min_ms", "observations_from",
]
