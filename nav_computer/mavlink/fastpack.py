"""MAVLink 2 framing without pymavlink's per-message objects for the 50 Hz messages, and the
LOCAL_POSITION_NED_COV covariance layout."""

from __future__ import annotations

import struct

import numpy as np
from pymavlink.dialects.v20 import common as mav2


class FastPacker:
    """MAVLink 2 framing of one message type without pymavlink's per-message objects, for the
    50 Hz messages (GLOBAL_POSITION_INT, ATTITUDE): the same bytes as pymavlink's
    ``MAVLink.send(msg_encode(...))`` (payload by the dialect's own ``struct`` in wire order,
    trailing zeros stripped, header, CRC-16/MCRF4XX with the message's CRC extra, by pymavlink's
    ``x25crc``) and the same bookkeeping (seq, packet and byte totals).  Golden test:
    tests/nav_process/test_mavlink_fastpack.py (byte-identical to pymavlink, parsed by it)."""

    def __init__(self, msg_cls):
        if any(msg_cls.array_lengths) or "char" in "".join(getattr(msg_cls, "fieldtypes", [])):
            raise ValueError(f"{msg_cls.msgname}: arrays / strings are not fast-packed")
        self.name = msg_cls.msgname
        self.msg_id = msg_cls.id
        self.crc_extra = bytes([msg_cls.crc_extra])
        self.payload = msg_cls.unpacker  # struct.Struct of the wire order
        self.order = tuple(msg_cls.fieldnames.index(f) for f in msg_cls.ordered_fieldnames)
        self._hdr = struct.Struct("<BBBBBBBHB")

    def frame(self, mav, *args) -> bytes:
        """The frame of ``msg_encode(*args)`` (arguments in the encode order) at ``mav.seq``."""
        payload = self.payload.pack(*[args[i] for i in self.order])
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        head = self._hdr.pack(0xFD, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                              self.msg_id & 0xFFFF, self.msg_id >> 16)
        body = head[1:] + payload[:plen]
        crc = mav2.x25crc(body)
        crc.accumulate(self.crc_extra)
        return head + payload[:plen] + struct.pack("<H", crc.crc)


_FAST_OK = float(mav2.WIRE_PROTOCOL_VERSION) == 2.0
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_UPPER9 = np.triu_indices(9)


def ned_covariance_upper(sol) -> list[float]:
    """LOCAL_POSITION_NED_COV.covariance: row-major upper triangle (45) of the 9x9 covariance of
    (x, y, z, vx, vy, vz, ax, ay, az) NED, from a NavSolution's ENU blocks (P_ned = T P_enu T',
    T the ENU -> NED permutation with the sign of up); acceleration is not estimated: NaN."""
    full = np.full((9, 9), np.nan)
    pp = np.asarray(sol.pos_cov_enu_m2, float)
    vv = np.asarray(sol.vel_cov_enu_m2ps2, float)
    pv = getattr(sol, "pos_vel_cov_enu_m2ps", None)
    pv = np.zeros((3, 3)) if pv is None else np.asarray(pv, float)
    t = _ENU_TO_NED
    full[:3, :3] = t @ pp @ t.T
    full[3:6, 3:6] = t @ vv @ t.T
    full[:3, 3:6] = t @ pv @ t.T
    full[3:6, :3] = full[:3, 3:6].T
    return full[_UPPER9].tolist()


