"""Station messages: 1005 / 1006 (antenna reference point, 1006 with the antenna height) and
1033 (receiver and antenna descriptors), RTCM 10403.3 §3.5.3 and §3.5.6 (Tables 3.5-8, 3.5-9 and
3.5-12 / 3.5-13)."""

from __future__ import annotations

from archytas.contracts.rtcm3.framing import BitWriter, frame
from archytas.contracts.rtcm3.messages import StationDescriptor, StationPosition

ANTENNA_HEIGHT_LSB_M = 1e-4  # DF028
MAX_DESCRIPTOR_CHARS = 31  # DF029/DF032/DF227/DF229/DF231 may count to 255; IGS names are 20


def _arp_bits(b: BitWriter, pos: StationPosition, msg_type: int) -> None:
    b.u(msg_type, 12)
    b.u(pos.station_id, 12)
    b.u(pos.itrf_year, 6)
    b.u(pos.gps, 1)
    b.u(pos.glonass, 1)
    b.u(pos.galileo, 1)
    b.u(pos.reference_station, 1)
    b.s(round(pos.arp_ecef_m[0] / 1e-4), 38)
    b.u(pos.single_oscillator, 1)
    b.u(0, 1)  # DF001 reserved
    b.s(round(pos.arp_ecef_m[1] / 1e-4), 38)
    b.u(pos.quarter_cycle, 2)
    b.s(round(pos.arp_ecef_m[2] / 1e-4), 38)


def encode_1005(pos: StationPosition) -> bytes:
    b = BitWriter()
    _arp_bits(b, pos, 1005)
    return frame(b.to_bytes())


def encode_1006(pos: StationPosition) -> bytes:
    """1006: the 1005 fields plus DF028, the antenna height above the marker (0.1 mm, 0-6.5535 m);
    a ``pos`` without a height is refused (a 1005 is the message for that)."""
    if pos.antenna_height_m is None:
        raise ValueError("1006 needs antenna_height_m (a position without one is a 1005)")
    h = round(pos.antenna_height_m / ANTENNA_HEIGHT_LSB_M)
    if not 0 <= h < 1 << 16:
        raise ValueError(f"antenna height {pos.antenna_height_m} m outside DF028's 0-6.5535 m")
    b = BitWriter()
    _arp_bits(b, pos, 1006)
    b.u(h, 16)
    return frame(b.to_bytes())


def encode_1033(d: StationDescriptor) -> bytes:
    """1033: antenna descriptor (IGS name), setup id, antenna serial, receiver type, firmware,
    receiver serial; each string ISO 8859-1, at most 31 characters here."""
    for name in ("antenna", "antenna_serial", "receiver", "firmware", "receiver_serial"):
        v = getattr(d, name)
        if len(v) > MAX_DESCRIPTOR_CHARS:
            raise ValueError(f"1033 {name} {v!r} longer than {MAX_DESCRIPTOR_CHARS} characters")
    b = BitWriter()
    b.u(1033, 12)
    b.u(d.station_id, 12)
    b.text(d.antenna)  # DF029, DF030
    b.u(d.antenna_setup_id, 8)  # DF031
    b.text(d.antenna_serial)  # DF032, DF033
    b.text(d.receiver)  # DF227, DF228
    b.text(d.firmware)  # DF229, DF230
    b.text(d.receiver_serial)  # DF231, DF232
    return frame(b.to_bytes())
