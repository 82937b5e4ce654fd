"""What the rover receiver answers on a serial-like port (the bridge's UBX TCP clients and its
pseudo-terminal): UBX commands in, UBX answers out, and the port's own output configuration.

Pure logic, no sockets: ``UbxPort.feed(bytes) -> [answer frames]`` and ``UbxPort.wants(frame)``
(whether an output frame goes out on this port at its configured rate).  One ``UbxPort`` per TCP
connection and one for the pty, as a receiver has one configuration per I/O port.

The receiver emulated is a u-blox M8 (protocol 18, the message layouts of
``archytas.contracts.ubx``).  Answers, after the u-blox 8 / M8 receiver description:

- MON-VER poll (no payload): MON-VER.
- CFG-MSG poll (2 bytes): CFG-MSG (8 bytes: the rate on each port, ours in UART1), ACK-ACK.
- CFG-MSG set (3 or 8 bytes): ACK-ACK for rate 0 of any message and rate >= 1 of a message this
  receiver emits; ACK-NAK for rate >= 1 of one it cannot emit.
- CFG-RATE poll (no payload): CFG-RATE, ACK-ACK.  Set (6 bytes): ACK-ACK if measRate x navRate
  is the scenario's epoch interval (the emulator's rate is the scenario's), else ACK-NAK.
- CFG-PRT poll (0-1 bytes): CFG-PRT (UART1), ACK-ACK.  Set (20 bytes): ACK-ACK, baud recorded.
- CFG-VALSET: ACK-ACK if every key is CFG-MSGOUT-UBX_* on UART1/USB (as CFG-MSG), CFG-RATE-MEAS
  / -NAV (as CFG-RATE) or CFG-UART1-BAUDRATE; ACK-NAK otherwise, nothing applied (atomic).
- CFG-NAV5, CFG-NAVX5, CFG-SBAS, CFG-GNSS, CFG-INF, CFG-TP5, CFG-ITFM, CFG-CFG, CFG-PM2,
  CFG-RXM (the settings autopilot and gpsd drivers write, then read back): a set whose length
  is the message's is recorded and gets ACK-ACK; a poll is answered with the payload recorded
  last, then ACK-ACK (ACK-NAK when none was set).  They do not change the emulated solution:
  its receiver model has no dynamic-model filter, no SBAS and no other constellation, and this
  is said here rather than by refusing, which would stop those drivers' configuration.
- Any other CFG message: ACK-NAK (not implemented here: a NAK says so, where silence would make
  a driver wait for its timeout).
- Anything else valid (NAV/RXM polls, ...): nothing (counted).  Bad checksum, garbage, NMEA,
  RTCM: nothing (counted).

A CFG message whose payload pyubx2 cannot parse gets ACK-NAK.  ``feed`` never raises.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from archytas.contracts import ubx

UART1 = 1  # the port index our TCP clients and pty stand for (CFG-MSG's rate array, CFG-PRT)
MAX_FRAME = 4096  # no command a driver sends is longer; longer declared lengths are garbage
MAX_PENDING = 16384  # bytes kept while waiting for the rest of a frame

# what this receiver can emit (rate >= 1 accepted), class/id -> name
EMITTED: dict[tuple[int, int], str] = {
    ubx.RXM_RAWX: "RXM-RAWX", ubx.NAV_PVT: "NAV-PVT", ubx.NAV_SAT: "NAV-SAT",
    ubx.NAV_CLOCK: "NAV-CLOCK", ubx.AID_HUI: "AID-HUI", ubx.NAV_TIMEGPS: "NAV-TIMEGPS",
    ubx.NAV_DOP: "NAV-DOP", ubx.NAV_STATUS: "NAV-STATUS", ubx.NAV_VELNED: "NAV-VELNED",
    ubx.RXM_SFRBX: "RXM-SFRBX",
}
MON_VER_STRINGS = ("ROM CORE 3.01 (107888)", "00080000",
                   ("FWVER=SPG 3.01", "PROTVER=18.00", "MOD=ARCHYTAS-EMU", "GPS"))
# settings recorded and echoed, no effect on the solution: (class, id) -> (name, set lengths)
RECORDED: dict[tuple[int, int], tuple[str, tuple[int, ...]]] = {
    (0x06, 0x24): ("CFG-NAV5", (36,)), (0x06, 0x23): ("CFG-NAVX5", (40, 44)),
    (0x06, 0x16): ("CFG-SBAS", (8,)), (0x06, 0x3E): ("CFG-GNSS", ()),  # 4 + 8 n
    (0x06, 0x02): ("CFG-INF", ()),  # 10 n (a 1-byte payload is its poll)
    (0x06, 0x31): ("CFG-TP5", (32,)), (0x06, 0x39): ("CFG-ITFM", (8,)),
    (0x06, 0x09): ("CFG-CFG", (12, 13)), (0x06, 0x3B): ("CFG-PM2", (44, 48)),
    (0x06, 0x11): ("CFG-RXM", (2,)),
}
CFG_NAMES = {ubx.CFG_MSG: "CFG-MSG", ubx.CFG_RATE: "CFG-RATE", ubx.CFG_PRT: "CFG-PRT",
             ubx.CFG_VALSET: "CFG-VALSET", **{k: v[0] for k, v in RECORDED.items()}}
IN_PROTO = 0x01 | 0x02 | 0x20  # UBX, NMEA, RTCM 3 accepted (NMEA and RTCM are read and dropped)
OUT_PROTO = 0x01  # UBX only


@dataclass
class UbxPort:
    """One I/O port of the emulated receiver."""

    epoch_interval_ms: int  # 1000 / scenario.gnss.rate_hz
    baud: int = 115200
    rates: dict[tuple[int, int], int] = field(default_factory=lambda: dict.fromkeys(EMITTED, 1))
    counts: Counter[str] = field(default_factory=Counter)
    _buf: bytearray = field(default_factory=bytearray)
    _sent: Counter[tuple[int, int]] = field(default_factory=Counter)
    settings: dict[tuple[int, int], bytes] = field(default_factory=dict)  # RECORDED, last set

    # ------------------------------------------------------------------ output side
    def wants(self, frame_bytes: bytes) -> bool:
        """Whether this output frame goes out here: its message's rate is >= 1 and this is its
        rate-th occurrence (rate N: every N-th epoch, as CFG-MSG defines).  RXM-SFRBX is output
        as subframes are decoded, not per epoch: any rate >= 1 passes every frame."""
        if len(frame_bytes) < 4:
            return False
        key = (frame_bytes[2], frame_bytes[3])
        rate = self.rates.get(key, 0)
        if rate <= 0:
            return False
        if key == ubx.RXM_SFRBX:
            return True
        n = self._sent[key]
        self._sent[key] = n + 1
        return n % rate == 0

    # ------------------------------------------------------------------ input side
    def feed(self, data: bytes) -> list[bytes]:
        """Bytes from the consumer -> answer frames (in order).  Never raises."""
        try:
            return self._feed(bytes(data))
        except Exception:  # noqa: BLE001 -- a consumer's bytes must never stop the port
            self.counts["internal_error"] += 1
            self._buf.clear()
            return []

    def _feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        out: list[bytes] = []
        buf = self._buf
        while True:
            i = buf.find(ubx.SYNC)
            if i < 0:
                keep = 1 if buf.endswith(b"\xb5") else 0  # maybe the first half of a sync
                self.counts["other_bytes"] += len(buf) - keep
                del buf[:len(buf) - keep]
                break
            if i > 0:
                self.counts["other_bytes"] += i
                del buf[:i]
            if len(buf) < 6:
                break
            n = int.from_bytes(buf[4:6], "little")
            if n > MAX_FRAME:
                self.counts["bad_length"] += 1
                del buf[:2]
                continue
            if len(buf) < n + 8:
                if len(buf) > MAX_PENDING:
                    self.counts["overflow"] += 1
                    buf.clear()
                break
            frame = bytes(buf[:n + 8])
            if ubx.checksum(frame[2:-2]) != frame[-2:]:
                self.counts["bad_checksum"] += 1
                del buf[:2]  # resynchronise on the next sync pair
                continue
            del buf[:n + 8]
            out += self.handle(frame)
        return out

    def handle(self, frame: bytes) -> list[bytes]:
        """One checked frame -> its answers."""
        cls, mid, payload = frame[2], frame[3], frame[6:-2]
        key = (cls, mid)
        if key == ubx.MON_VER and not payload:
            self.counts["MON-VER poll"] += 1
            sw, hw, ext = MON_VER_STRINGS
            return [ubx.encode_mon_ver(sw, hw, ext)]
        if cls != ubx.CLASS_CFG:
            self.counts["ignored"] += 1
            return []
        try:
            if key == ubx.CFG_MSG:
                return self._cfg_msg(payload)
            if key == ubx.CFG_RATE:
                return self._cfg_rate(payload)
            if key == ubx.CFG_PRT:
                return self._cfg_prt(payload)
            if key == ubx.CFG_VALSET:
                return self._cfg_valset(frame)
            if key in RECORDED:
                return self._cfg_recorded(key, payload)
        except (ValueError, KeyError, IndexError, TypeError):
            return self._ack(key, False, "unparsable")
        return self._ack(key, False, "not implemented")

    def _ack(self, key: tuple[int, int], ok: bool, why: str) -> list[bytes]:
        name = CFG_NAMES.get(key, f"CFG 0x{key[1]:02X}")
        self.counts[f"{'ACK' if ok else 'NAK'} {name} ({why})"] += 1
        return [ubx.encode_ack(key[0], key[1], ok)]

    def _set_rate(self, key: tuple[int, int], rate: int) -> bool:
        if rate >= 1 and key not in EMITTED:
            return False
        self.rates[key] = rate
        self._sent[key] = 0
        return True

    def _cfg_msg(self, p: bytes) -> list[bytes]:
        if len(p) == 2:
            key = (p[0], p[1])
            rates = [0] * 6
            rates[UART1] = self.rates.get(key, 0)
            return [ubx.encode_cfg_msg_rates(p[0], p[1], tuple(rates))] + \
                self._ack(ubx.CFG_MSG, True, "poll")
        if len(p) == 3:
            rate = p[2]
        elif len(p) == 8:
            rate = p[2 + UART1]
        else:
            return self._ack(ubx.CFG_MSG, False, "bad length")
        ok = self._set_rate((p[0], p[1]), rate)
        return self._ack(ubx.CFG_MSG, ok, "set" if ok else "message not emitted")

    def _cfg_rate(self, p: bytes) -> list[bytes]:
        if not p:
            return [ubx.encode_cfg_rate(self.epoch_interval_ms, 1, 1)] + \
                self._ack(ubx.CFG_RATE, True, "poll")
        if len(p) != 6:
            return self._ack(ubx.CFG_RATE, False, "bad length")
        meas = int.from_bytes(p[0:2], "little")
        nav = int.from_bytes(p[2:4], "little")
        ok = meas * max(nav, 1) == self.epoch_interval_ms
        return self._ack(ubx.CFG_RATE, ok, "set" if ok else "rate is the scenario's")

    def _cfg_prt(self, p: bytes) -> list[bytes]:
        if len(p) <= 1:
            return [ubx.encode_cfg_prt_uart(UART1, self.baud, IN_PROTO, OUT_PROTO)] + \
                self._ack(ubx.CFG_PRT, True, "poll")
        if len(p) != 20:
            return self._ack(ubx.CFG_PRT, False, "bad length")
        if p[0] in (1, 2):  # a UART: record the baud rate (a pty and TCP do not enforce it)
            baud = int.from_bytes(p[8:12], "little")
            if baud <= 0:
                return self._ack(ubx.CFG_PRT, False, "baud rate 0")
            self.baud = baud
        return self._ack(ubx.CFG_PRT, True, "set")

    def _cfg_recorded(self, key: tuple[int, int], p: bytes) -> list[bytes]:
        _, lengths = RECORDED[key]
        is_poll = not p or (key == (0x06, 0x02) and len(p) == 1)  # CFG-INF polls by protocol
        if is_poll:
            if key == (0x06, 0x02) or key not in self.settings:
                return self._ack(key, False, "poll of a setting never made")
            return [ubx.frame(*key, self.settings[key])] + self._ack(key, True, "poll")
        ok = len(p) in lengths if lengths else (
            (len(p) - 4) % 8 == 0 if key == (0x06, 0x3E) else len(p) % 10 == 0)
        if not ok:
            return self._ack(key, False, "bad length")
        self.settings[key] = bytes(p)
        return self._ack(key, True, "recorded, no effect")

    def _cfg_valset(self, frame: bytes) -> list[bytes]:
        from pyubx2 import SET, UBXMessage, UBXReader

        m = UBXReader.parse(frame, msgmode=SET)
        keys = [(k, v) for k, v in vars(m).items() if k.startswith("CFG_")]
        # pyubx2 stops quietly at a key it cannot read: the keys it read must account for the
        # whole payload (4 header bytes + the key/value pairs), else the command is refused
        if not keys or UBXMessage.config_set(1, 0, keys).payload[4:] != frame[10:-2]:
            return self._ack(ubx.CFG_VALSET, False, "unparsable")
        applied: list[tuple[str, int]] = []
        names = {v.replace("-", "_"): k for k, v in EMITTED.items()}
        for attr, value in keys:
            if attr.startswith("CFG_MSGOUT_UBX_"):
                body, _, port = attr.removeprefix("CFG_MSGOUT_UBX_").rpartition("_")
                if port not in ("UART1", "USB") or (int(value) >= 1 and body not in names):
                    return self._ack(ubx.CFG_VALSET, False, f"key {attr}")
                applied.append((body, int(value)))
            elif attr in ("CFG_RATE_MEAS", "CFG_RATE_NAV"):
                applied.append((attr, int(value)))
            elif attr == "CFG_UART1_BAUDRATE":
                applied.append((attr, int(value)))
            else:
                return self._ack(ubx.CFG_VALSET, False, f"key {attr}")
        vals = dict(applied)
        meas = vals.get("CFG_RATE_MEAS", self.epoch_interval_ms)
        if ("CFG_RATE_MEAS" in vals or "CFG_RATE_NAV" in vals) and \
                meas * max(vals.get("CFG_RATE_NAV", 1), 1) != self.epoch_interval_ms:
            return self._ack(ubx.CFG_VALSET, False, "rate is the scenario's")
        for k, v in applied:
            if k == "CFG_UART1_BAUDRATE":
                self.baud = v
            elif k in names:
                self._set_rate(names[k], v)
            # else: rate 0 of a message this receiver does not emit -- nothing to stop
        return self._ack(ubx.CFG_VALSET, True, "set")
