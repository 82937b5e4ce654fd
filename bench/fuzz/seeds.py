"""The seed corpus: real recorded wire bytes of a run folder (``archytas run half-doublet
--duration 10 --seed 3 --out RUN_DIR``: rover.ubx, base.rtcm3, can.log, telemetry.tlog,
truth.bin), the project's encoders (RTCM 3 message types the run did not send, fault commands,
MAVLink commands), the scenario files and an almanac / RINEX record, each prefixed with the
target's mode byte (bench/fuzz/targets.py).  Small: a few files per target."""

from __future__ import annotations

import hashlib
import io
import os
import struct
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

YUMA = b"""******** Week 373 almanac for PRN-07 ********
ID:                         07
Health:                     000
Eccentricity:               0.1000000000E-001
Time of Applicability(s):  7200.0000
Orbital Inclination(rad):   0.9600000000
Rate of Right Ascen(r/s):  -0.8000000000E-008
SQRT(A)  (m 1/2):           5153.600000
Right Ascen at Week(rad):  -0.2100000000E+001
Argument of Perigee(rad):   0.500000000
Mean Anom(rad):             0.1200000000E+001
Af0(s):                     0.1000000000E-003
Af1(s/s):                   0.1000000000E-010
week:                        373
"""


def _rinex(version: str) -> bytes:
    from archytas.gnss.constellation import nominal_reference_ephemerides

    e = nominal_reference_ephemerides()[0]

    def d(v):
        return f"{v:19.12E}".replace("E", "D")

    if version == "2":
        head = ("     2.11           N: GPS NAV DATA                         RINEX VERSION / TYPE\n"
                "                                                            END OF HEADER\n"
                f" 7 26 05 31  2  0  0.0{d(e.af0_s)}{d(e.af1_sps)}{d(0.0)}\n")
        ind = "   "
    else:
        head = ("     3.04           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE\n"
                "                                                            END OF HEADER\n"
                f"G07 2026 05 31 02 00 00{d(e.af0_s)}{d(e.af1_sps)}{d(0.0)}\n")
        ind = "    "
    rows = [(e.iode, e.crs_m, e.delta_n_radps, e.m0_rad), (e.cuc_rad, e.e, e.cus_rad,
            e.sqrt_a_sqrtm), (e.toe_s, e.cic_rad, e.omega0_rad, e.cis_rad),
            (e.i0_rad, e.crc_m, e.omega_rad, e.omega_dot_radps), (e.idot_radps, 1.0, e.week, 0.0),
            (2.0, 0.0, e.tgd_s, e.iodc), (0.0, 4.0)]
    return (head + "".join(ind + "".join(d(v) for v in r) + "\n" for r in rows)).encode()


def _frames(buf: bytes, split) -> list[bytes]:
    out, i = [], 0
    while i < len(buf):
        n = split(buf, i)
        if n is None or i + n > len(buf):
            break
        out.append(buf[i:i + n])
        i += n
    return out


def _ubx_split(b: bytes, i: int):
    return 8 + int.from_bytes(b[i + 4:i + 6], "little") if b[i:i + 2] == b"\xb5\x62" else None


def _rtcm_split(b: bytes, i: int):
    return 6 + (((b[i + 1] & 3) << 8) | b[i + 2]) if b[i] == 0xD3 else None


def _one_per_type(frames: list[bytes], key, per_type: int = 2) -> list[bytes]:
    seen: dict = {}
    out = []
    for f in frames:
        k = key(f)
        if seen.get(k, 0) < per_type:
            seen[k] = seen.get(k, 0) + 1
            out.append(f)
    return out


def _can_bytes(msgs) -> bytes:
    """CAN messages in imu_can's input layout: flags, id (4 LE), length, data, timestamp."""
    out = b""
    for m in msgs:
        flags = 0x10 | (1 if m.is_extended_id else 0) | (2 if m.is_error_frame else 0)
        d = bytes(m.data)
        out += bytes([flags]) + m.arbitration_id.to_bytes(4, "little") + bytes([len(d)]) + d
        out += struct.pack("<d", m.timestamp)
    return out


def _tlog_packets(buf: bytes) -> list[bytes]:
    out, i = [], 0
    while i + 9 < len(buf):
        p = buf[i + 8:]
        if p[0] == 0xFD:
            n = 12 + p[1] + (13 if p[2] & 1 else 0)
        elif p[0] == 0xFE:
            n = 8 + p[1]
        else:
            break
        out.append(p[:n])
        i += 8 + n
    return out


def _mavlink_datagrams() -> list[bytes]:
    from pymavlink.dialects.v20 import common as mav

    s = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    n = float(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    msgs = [
        s.param_set_encode(1, 1, b"NAV_HDELAY", 0.2, 9),
        s.param_set_encode(1, 1, b"SYS_FAILURE_EN", 1.0, 9),
        s.param_set_encode(1, 1, b"NAV_HDELAY", float("nan"), 9),
        s.param_request_list_encode(1, 1),
        s.param_request_read_encode(1, 1, b"", 3),
        s.command_long_encode(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, n, 0, 0, 0, 0, 0, 0),
        s.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, n, 100000, 0, 0, 0, 0,
                              0),
        s.command_long_encode(1, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, n, 0, 0, 0, 0, 0, 0),
        s.command_long_encode(1, 1, mav.MAV_CMD_INJECT_FAILURE, 0, 4, 1, 0, 0, 0, 0, 0),
        s.command_int_encode(1, 1, 0, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, n, 0, 0, 0, 0, 0, 0),
        s.command_long_encode(1, 1, mav.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0),
        s.mission_count_encode(1, 1, 3, 0),
        s.mission_request_list_encode(1, 1, 0),
        s.mission_request_int_encode(1, 1, 0, 0),
        s.mission_clear_all_encode(1, 1, 0),
    ]
    return [m.pack(s) for m in msgs]


def _fault_commands() -> list[bytes]:
    from archytas.contracts import faults as F

    out = []
    for kind, spec in F.CATALOGUE.items():
        # a required value in range: a PRN, the first choice, else 1 (a latitude, a count)
        params = {p.name: (7 if p.name == "prn" else (p.choices[0] if p.choices else 1))
                  for p in spec.params if p.required}
        out.append(F.encode_command(F.inject(F.validate_fault(
            spec.targets[0], kind, 1.0, 2.0, params, fault_id=kind))))
    return out + [F.encode_command(F.clear("x")), F.encode_command(F.clear())]


def _rtcm_vectors() -> list[bytes]:
    from archytas.contracts.rtcm3 import (
        StationDescriptor,
        StationPosition,
        encode_1005,
        encode_1006,
        encode_1033,
    )

    pos = StationPosition(station_id=1, arp_ecef_m=(-2.7e6, -4.3e6, 3.8e6))
    out = [encode_1005(pos)]
    try:
        out.append(encode_1006(StationPosition(station_id=1, arp_ecef_m=(-2.7e6, -4.3e6, 3.8e6),
                                               antenna_height_m=1.5)))  # noqa: E501
    except TypeError:
        pass
    try:
        out.append(encode_1033(StationDescriptor(station_id=1, antenna="ANT", antenna_serial="1",
                                                 receiver="RX", firmware="1.0",
                                                 receiver_serial="2")))
    except TypeError:
        pass
    return out


def build(run: Path, corpus: Path) -> None:
    run = Path(run)
    ubx = (run / "rover.ubx").read_bytes()
    rtcm = (run / "base.rtcm3").read_bytes()
    can_text = (run / "can.log").read_text()
    tlog = (run / "telemetry.tlog").read_bytes()
    truth = (run / "truth.bin").read_bytes()
    ufr = _frames(ubx, _ubx_split)
    rfr = _frames(rtcm, _rtcm_split)
    seeds: dict[str, list[bytes]] = {}
    seeds["ubx"] = [b"\x00" + f for f in _one_per_type(ufr, lambda f: f[2:4])]
    seeds["ubx_stream"] = [b"\x00" + ubx[:1200], b"\x00" + ubx[1200:2600], b"\x08\x05\x11\x40"
                           b"\x07\x02\x30\x01\x09" + ubx[2600:3600]]
    rvec = _rtcm_vectors()
    seeds["rtcm3"] = [b"\x00" + f for f in _one_per_type(rfr + rvec,
                                                          lambda f: f[3:5][0] << 4 | f[4] >> 4)]
    seeds["rtcm_stream"] = [b"\x00" + rtcm[:1000], b"\x00" + rtcm[1000:]]
    seeds["framing"] = [b"\x00\x00" + ubx[:600], b"\x01\x00" + rtcm[:600],
                        b"\x00\x04\x03\x07\x21\x02" + ubx[600:1000]]
    import can

    msgs = list(can.io.CanutilsLogReader(io.StringIO("".join(
        ln + "\n" for ln in can_text.splitlines()[:400]))))
    seeds["imu_can"] = [b"\x00" + _can_bytes(msgs[k:k + 12]) for k in range(0, 120, 12)]
    seeds["imu_can"].append(b"\x01" + _can_bytes(msgs[200:236]))
    seeds["mavlink_inbound"] = [b"\x01" + d for d in _mavlink_datagrams()]
    pk = _tlog_packets(tlog)
    seeds["gcs_telemetry"] = [b"\x01" + b"".join(pk[k:k + 25]) for k in range(0, 400, 25)]
    recs = []
    i = 0
    while i + 4 <= len(truth) and len(recs) < 4:
        (n,) = struct.unpack_from("<I", truth, i)
        recs.append(truth[i + 4:i + 4 + n])
        i += 4 + n
    seeds["truth"] = [b"\x00" + r for r in recs[:3]]
    seeds["faults"] = _fault_commands()
    from archytas.scenario import SCENARIO_DIR

    seeds["scenario"] = [p.read_bytes() for p in sorted(SCENARIO_DIR.glob("*.toml"))]
    can_lines = "".join(ln + "\n" for ln in can_text.splitlines()[:30]).encode()
    seeds["wirelog"] = [b"\x00" + ubx[:1500], b"\x01" + rtcm[:1200], b"\x02" + truth[:i],
                        b"\x03" + can_lines]
    seeds["almanac"] = [b"\x00" + YUMA, b"\x01" + _rinex("2"), b"\x01" + _rinex("3")]
    total = 0
    for t, items in seeds.items():
        d = corpus / t
        d.mkdir(parents=True, exist_ok=True)
        for s in items:
            (d / ("seed-" + hashlib.sha1(s).hexdigest()[:16])).write_bytes(s)  # noqa: S324
        total += sum(len(s) for s in items)
        print(f"{t:<16} {len(items):>3} seeds {sum(len(s) for s in items):>7} B")
    print(f"total {total} B")
