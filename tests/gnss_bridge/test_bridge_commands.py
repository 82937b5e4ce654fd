"""The rover's answers to UBX commands on a bridge port (emulators/gnss_bridge/commands.py), with
commands built by pyubx2 (the driver side) and answers parsed by pyubx2.  References: the u-blox
8 / M8 receiver description (poll forms, ACK-ACK/ACK-NAK carrying the command's class and id,
CFG-MSG rate semantics) and the sequences gpsd 3.22 and ArduPilot's AP_GPS_UBLOX send."""

from __future__ import annotations

import pytest
from pyubx2 import POLL, SET, UBXMessage, UBXReader

from archytas.contracts import ubx
from emulators.gnss_bridge.commands import UbxPort


def port() -> UbxPort:
    return UbxPort(epoch_interval_ms=1000)


def answers(p: UbxPort, *msgs) -> list:
    data = b"".join(m if isinstance(m, bytes) else m.serialize() for m in msgs)
    return [UBXReader.parse(a) for a in p.feed(data)]


def ack(m) -> tuple[str, int, int]:
    return (m.identity, m.clsID, m.msgID)


def test_mon_ver_poll():
    (m,) = answers(port(), UBXMessage("MON", "MON-VER", POLL))
    assert m.identity == "MON-VER"
    exts = [getattr(m, f"extension_{i:02d}").rstrip(b"\0") for i in range(1, 5)]
    assert b"PROTVER=18.00" in exts and m.hwVersion.rstrip(b"\0") == b"00080000"


def test_cfg_msg_set_and_poll_change_the_output():
    p = port()
    pvt = ubx.frame(*ubx.NAV_PVT, b"\0" * 92)
    # GIVEN the default: every message we emit at rate 1
    assert p.wants(pvt)
    # WHEN NAV-PVT is set to every 2nd epoch (8-byte form, UART1 = 2)
    (a,) = answers(p, UBXMessage("CFG", "CFG-MSG", SET, msgClass=1, msgID=7, rateUART1=2))
    assert ack(a) == ("ACK-ACK", 6, 1)
    # THEN it goes out every other epoch, and a poll reports rate 2 on UART1
    assert [p.wants(pvt) for _ in range(4)] == [True, False, True, False]
    r, a = answers(p, UBXMessage("CFG", "CFG-MSG", POLL, msgClass=1, msgID=7))
    assert (r.identity, r.rateUART1, r.rateUSB) == ("CFG-MSG", 2, 0) and a.identity == "ACK-ACK"
    # AND rate 0 (3-byte form) switches it off
    (a,) = answers(p, ubx.frame(6, 1, bytes((1, 7, 0))))
    assert a.identity == "ACK-ACK" and not any(p.wants(pvt) for _ in range(3))


def test_cfg_msg_nak_for_a_message_not_emitted():
    p = port()
    a, b = answers(p, UBXMessage("CFG", "CFG-MSG", SET, msgClass=1, msgID=0x06, rateUART1=1),
                   UBXMessage("CFG", "CFG-MSG", SET, msgClass=0xF0, msgID=0x00, rateUART1=0))
    # NAV-SOL on: not emitted -> NAK; NMEA GGA off: nothing to stop -> ACK
    assert ack(a) == ("ACK-NAK", 6, 1) and ack(b) == ("ACK-ACK", 6, 1)


def test_cfg_rate_is_the_scenarios():
    p = port()
    r, a = answers(p, UBXMessage("CFG", "CFG-RATE", POLL))
    assert (r.measRate, r.navRate, r.timeRef, a.identity) == (1000, 1, 1, "ACK-ACK")
    (ok,) = answers(p, UBXMessage("CFG", "CFG-RATE", SET, measRate=1000, navRate=1, timeRef=1))
    (nak,) = answers(p, UBXMessage("CFG", "CFG-RATE", SET, measRate=200, navRate=1, timeRef=1))
    assert ok.identity == "ACK-ACK" and ack(nak) == ("ACK-NAK", 6, 8)


def test_cfg_prt_poll_and_set():
    p = port()
    (a,) = answers(p, UBXMessage("CFG", "CFG-PRT", SET, portID=1, charLen=3, parity=4,
                                 baudRate=230400, inUBX=1, outUBX=1))
    assert ack(a) == ("ACK-ACK", 6, 0)
    r, a = answers(p, UBXMessage("CFG", "CFG-PRT", POLL))
    assert (r.portID, r.baudRate, r.outUBX, r.inRTCM3) == (1, 230400, 1, 1)


def test_cfg_valset_known_keys_applied_unknown_refused_atomically():
    p = port()
    pvt = ubx.frame(*ubx.NAV_PVT, b"\0" * 92)
    (a,) = answers(p, UBXMessage.config_set(1, 0, [("CFG_MSGOUT_UBX_NAV_PVT_UART1", 0),
                                                   ("CFG_RATE_MEAS", 1000)]))
    assert ack(a) == ("ACK-ACK", 6, 0x8A) and not p.wants(pvt)
    (a,) = answers(p, UBXMessage.config_set(1, 0, [("CFG_MSGOUT_UBX_NAV_PVT_UART1", 1),
                                                   ("CFG_NAVSPG_DYNMODEL", 8)]))
    assert ack(a) == ("ACK-NAK", 6, 0x8A) and not p.wants(pvt)  # nothing applied


def test_driver_settings_recorded_and_echoed():
    p = port()
    # a poll before any set: nothing to echo
    (a,) = answers(p, UBXMessage("CFG", "CFG-NAV5", POLL))
    assert ack(a) == ("ACK-NAK", 6, 0x24)
    # ArduPilot / PX4: dynamic model airborne <4g (8), then read back
    (a,) = answers(p, UBXMessage("CFG", "CFG-NAV5", SET, dynModel=8, fixMode=2))
    assert ack(a) == ("ACK-ACK", 6, 0x24)
    r, a = answers(p, UBXMessage("CFG", "CFG-NAV5", POLL))
    assert (r.identity, r.dynModel, r.fixMode, a.identity) == ("CFG-NAV5", 8, 2, "ACK-ACK")
    (a,) = answers(p, UBXMessage("CFG", "CFG-SBAS", SET, mode=0))
    assert ack(a) == ("ACK-ACK", 6, 0x16)
    (a,) = answers(p, ubx.frame(6, 0x24, b"\0" * 35))  # CFG-NAV5 one byte short
    assert ack(a) == ("ACK-NAK", 6, 0x24)


def test_unimplemented_cfg_is_nakked_other_classes_ignored():
    p = port()
    (a,) = answers(p, UBXMessage("CFG", "CFG-ODO", SET, useODO=1))
    assert ack(a) == ("ACK-NAK", 6, 0x1E)
    assert answers(p, UBXMessage("NAV", "NAV-PVT", POLL)) == []
    assert p.counts["ignored"] == 1


@pytest.mark.parametrize("junk", [
    b"$GPGGA,,,,,,0,,,,,,,,*66\r\n",  # NMEA
    bytes.fromhex("d300133ed7d30202980edeef34b4bd62ac0941986f33360b98"),  # RTCM 3 frame
    b"\xb5\x62\x06\x01\x03\x00\x01\x07\x01\x00\x00",  # bad checksum
    b"\xb5\x62\x06\x01\xff\xff",  # absurd length
    b"\xb5",
    bytes(range(256)) * 4,
])
def test_junk_never_answers_nor_raises(junk):
    p = port()
    assert p.feed(junk) == []
    # and a good command right after is still answered (resynchronised)
    assert [m.identity for m in answers(p, UBXMessage("MON", "MON-VER", POLL))] == ["MON-VER"]


def test_command_split_across_reads():
    p = port()
    b = UBXMessage("CFG", "CFG-RATE", POLL).serialize()
    assert p.feed(b[:3]) == [] and len(p.feed(b[3:])) == 2


def test_unparsable_valset_is_nakked():
    p = port()
    (a,) = answers(p, ubx.frame(6, 0x8A, b"\x00\x01\x00\x00\x01\x00\x91"))  # a key cut short
    assert a.identity == "ACK-NAK"
