"""MAVLink 2 message signing on the GCS link (pymavlink's support) and command authentication.

Key: 32 bytes.  ``ARCHYTAS_MAVLINK_KEY`` holds 64 hex digits (the key itself) or a passphrase
(key = SHA-256 of its UTF-8 bytes, as MAVProxy's ``signing setup`` does); or
``ARCHYTAS_MAVLINK_KEY_FILE`` names a file holding either.  No key = signing off.

    key = key_from_env()                       # None when not configured
    auth = CommandAuthenticator(key)           # require_signing defaults to key is not None
    auth.install(conn)                         # conn: a pymavlink mavutil connection
    msg = conn.recv_match(blocking=True, timeout=1)
    if msg is not None and auth.check(msg).accept: handle(msg)
    auth.stats()                               # refusals counted by reason and message type
    CommandAuthenticator(key, answer_refused=True)  # let refused commands reach check() (-> DENIED)
    SignedLink(key).install(gcs_conn)          # GCS end: sign, and refuse every unsigned message
    harden(mav)                                # verify-before-record signature check (below)

With signing on: outgoing messages are signed; of the incoming ones, those that change state
(``needs_signature``: PARAM_SET, COMMAND_LONG / COMMAND_INT other than the read-only requests in
``READ_ONLY_COMMANDS``, mission uploads and clears) are accepted only with a valid signature;
everything else (the GCS HEARTBEAT, PARAM_REQUEST_LIST / READ, MISSION_REQUEST_LIST,
REQUEST_MESSAGE, SET_MESSAGE_INTERVAL) may be unsigned, so a ground station connects and reads
with no configuration.  pymavlink itself drops a command that fails this
(``allow_unsigned_callback`` refuses it), and ``check`` refuses it again for connections built
without ``install``.

Authenticated by default: ``CommandAuthenticator(None, require_signing=True)`` (no key, signing
required) refuses every state-changing message (reason ``no_key``); running without
authentication is the explicit opt-out ``ARCHYTAS_MAVLINK_UNSIGNED=1`` (``unsigned_opt_out``).
Signatures are compared in constant time (``hmac.compare_digest``).

pymavlink 2.4.50's ``check_signature`` records a stream's timestamp BEFORE it verifies the
signature: one forged frame carrying the GCS's (link, system, component) and a timestamp near
2^48 makes every later genuine command a "replay" (an unauthenticated lock-out), and forged
frames with distinct stream keys grow ``stream_timestamps`` without bound.  ``harden(mav)``
replaces the method on that parser by one that verifies first and keeps at most
``MAX_STREAMS`` streams; ``CommandAuthenticator`` / ``SignedLink`` harden the parsers they set
up, and ``allow_unsigned`` hardens (and clears the poisoned streams of) any parser it is called
from that was set up by hand.

The GCS side (``SignedLink``): sign what it sends, and require a valid signature on EVERY
message it receives (telemetry included: a spoofed position is as bad as a spoofed command);
the others are dropped and counted ``unsigned:<MSG>`` / ``bad_signature:<MSG>``.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import string
import sys
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

COMMAND_IDS = frozenset({mavlink2.MAVLINK_MSG_ID_PARAM_SET, mavlink2.MAVLINK_MSG_ID_COMMAND_LONG,
                         mavlink2.MAVLINK_MSG_ID_COMMAND_INT})
COMMAND_TYPES = frozenset({"PARAM_SET", "COMMAND_LONG", "COMMAND_INT"})
ENV_KEY = "ARCHYTAS_MAVLINK_KEY"
ENV_KEY_FILE = "ARCHYTAS_MAVLINK_KEY_FILE"
ENV_UNSIGNED = "ARCHYTAS_MAVLINK_UNSIGNED"
# COMMAND_LONG / COMMAND_INT that only read, or choose what is sent: answered unsigned
READ_ONLY_COMMANDS = frozenset({
    mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink2.MAV_CMD_GET_HOME_POSITION,
})
# messages other than PARAM_SET / COMMAND_* that would change the vehicle's state
STATE_CHANGING_TYPES = frozenset({
    "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT", "SET_MODE", "SET_HOME_POSITION", "PARAM_EXT_SET",
})


def needs_signature(msg: Any) -> bool:
    """True for a received message that changes state (module doc); False for reads."""
    mtype = msg.get_type()
    if mtype in ("COMMAND_LONG", "COMMAND_INT"):
        return int(getattr(msg, "command", -1)) not in READ_ONLY_COMMANDS
    return mtype in STATE_CHANGING_TYPES


def unsigned_opt_out(env: dict[str, str] | None = None) -> bool:
    """``ARCHYTAS_MAVLINK_UNSIGNED``: 1/true/yes accepts unsigned state-changing messages;
    unset, empty, 0/false/no keeps them refused; anything else is an error."""
    env = os.environ if env is None else env
    v = env.get(ENV_UNSIGNED, "").strip().lower()
    if v in ("", "0", "false", "no"):
        return False
    if v in ("1", "true", "yes"):
        return True
    raise ValueError(f"{ENV_UNSIGNED}={env.get(ENV_UNSIGNED)!r}: expected 1/true/yes or 0/false/no")
_NAMES = {
    mavlink2.MAVLINK_MSG_ID_PARAM_SET: "PARAM_SET",
    mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: "COMMAND_LONG",
    mavlink2.MAVLINK_MSG_ID_COMMAND_INT: "COMMAND_INT",
}


def mavlink2_connection(device: str, source_system: int, source_component: int,
                        **kwargs: Any) -> Any:
    """A pymavlink ``mavutil`` connection that speaks MAVLink 2 (signing needs it) without the
    process-wide ``MAVLINK20`` environment switch: mavutil's parser is swapped for the v2
    ``common`` dialect's.  (``mavutil.mavlink_connection`` alone speaks MAVLink 1 unless
    ``MAVLINK20`` was set before ``set_dialect``.)"""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(device, source_system=source_system,
                                      source_component=source_component, **kwargs)
    conn.mav = mavlink2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    return conn


MAX_STREAMS = 256  # signed streams (link, system, component) a parser remembers


def _verified_check_signature(self: Any, msgbuf: bytearray, srcSystem: int,
                              srcComponent: int) -> bool:
    """pymavlink's ``MAVLink.check_signature`` (MAVLink 2 signing: SHA-256(key + frame)[:6],
    48-bit timestamp in 10 us units, per-stream monotonic; a new stream at most 60 s behind our
    clock), with the signature verified BEFORE the stream's timestamp is recorded."""
    if self.signing.secret_key is None:
        return False
    timestamp_buf = msgbuf[-12:-6]
    link_id = msgbuf[-13]
    tlow, thigh = self.mav_sign_unpacker.unpack(timestamp_buf)
    timestamp = tlow + (thigh << 32)
    h = hashlib.sha256()
    h.update(self.signing.secret_key)
    h.update(msgbuf[:-6])
    if not hmac.compare_digest(h.digest()[:6], bytes(msgbuf[-6:])):  # constant time
        return False
    streams = self.signing.stream_timestamps
    key = (link_id, srcSystem, srcComponent)
    last = streams.get(key)
    if last is not None:
        if timestamp <= last:
            return False  # a replay (or an old frame)
    elif timestamp + 6000 * 1000 < self.signing.timestamp:
        return False  # a new stream more than a minute behind our clock
    if last is None and len(streams) >= MAX_STREAMS:
        del streams[min(streams, key=streams.get)]  # forget the stalest stream
    streams[key] = timestamp
    self.signing.timestamp = max(self.signing.timestamp, timestamp)
    return True


def harden(mav: Any) -> Any:
    """Give one pymavlink ``MAVLink`` parser the verify-first signature check (module doc)."""
    if getattr(mav, "_archytas_hardened", False):
        return mav
    mav.check_signature = _verified_check_signature.__get__(mav)
    mav._archytas_hardened = True
    return mav


def passphrase_to_key(passphrase: str) -> bytes:
    """MAVProxy's rule: the signing key is SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_key(text: str) -> bytes:
    """64 hex digits -> those 32 bytes; anything else is a passphrase."""
    t = text.strip()
    if len(t) == 64 and all(c in string.hexdigits for c in t):
        return bytes.fromhex(t)
    if not t:
        raise ValueError("empty MAVLink signing key/passphrase")
    return passphrase_to_key(t)


def key_from_env(env: dict[str, str] | None = None) -> bytes | None:
    env = os.environ if env is None else env
    if env.get(ENV_KEY):
        return parse_key(env[ENV_KEY])
    if env.get(ENV_KEY_FILE):
        with open(env[ENV_KEY_FILE], encoding="utf-8") as fh:
            return parse_key(fh.read())
    return None


def signing_timestamp() -> int:
    """MAVLink signing timestamp: 10 us units since 2015-01-01 00:00:00 UTC."""
    return int((time.time() - 1420070400) * 100_000)


@dataclass(frozen=True)
class Decision:
    accept: bool
    # "signed" | "not_a_command" | "read_only" | "signing_off" | "unsigned" | "bad_signature" |
    # "no_key" (signing required but no key configured: nothing can be signed)
    reason: str


class CommandAuthenticator:
    """Accept/refuse of received commands, with counts.  ``feed(bytes)`` also parses raw bytes
    with its own pymavlink parser (never raises) -- the fuzzing entry point."""

    def __init__(self, key: bytes | None, require_signing: bool | None = None, link_id: int = 0,
                 src_system: int = 1, src_component: int = 1, answer_refused: bool = False) -> None:
        if key is not None and len(key) != 32:
            raise ValueError("MAVLink signing key must be 32 bytes")
        self.key = key
        # no key with require_signing: every state-changing message refused ("no_key")
        self.require_signing = (key is not None) if require_signing is None else require_signing
        self.link_id = link_id
        # answer_refused: pymavlink lets an unsigned / wrongly signed command through to
        # ``check`` (which refuses and counts it) so the application can answer it
        # (COMMAND_ACK DENIED); False: pymavlink drops it in the parser (no answer)
        self.answer_refused = answer_refused
        self.refused: Counter[str] = Counter()  # "<reason>:<MSG>"
        self.accepted: Counter[str] = Counter()
        self.parse_errors = 0
        self.messages = 0
        self.not_commands = 0
        self.internal_errors = 0
        self.last_error = ""
        self._badsig_seen: dict[int, int] = {}
        self._mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._mav.robust_parsing = True
        if key is not None:
            self._setup(self._mav)

    # -------------------------------------------------------------- pymavlink integration

    def _setup(self, mav: Any) -> None:
        mav.signing.secret_key = self.key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp())
        mav.signing.allow_unsigned_callback = self.allow_unsigned
        harden(mav)

    def install(self, conn: Any) -> None:
        """Sign what ``conn`` (a mavutil connection) sends and refuse unsigned commands it
        receives."""
        if self.key is None:
            return
        conn.setup_signing(
            self.key,
            sign_outgoing=True,
            allow_unsigned_callback=self.allow_unsigned,
            initial_timestamp=signing_timestamp(),
            link_id=self.link_id,
        )
        harden(conn.mav)

    def allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        """pymavlink's ``allow_unsigned_callback``: called for an unsigned or wrongly signed
        message; True lets it through (unsigned non-commands), False drops it (counted).
        A parser set up by hand (not through ``install``) is hardened here, the first time
        anything fails its check, and its stream table is cleared: a forged frame that just
        went through pymavlink's record-before-verify cannot lock the GCS out."""
        if not getattr(mav, "_archytas_hardened", False):
            harden(mav)
            mav.signing.stream_timestamps.clear()
        bad = mav.signing.badsig_count
        wrong = bad > self._badsig_seen.get(id(mav), 0)
        self._badsig_seen[id(mav)] = bad
        if msg_id in COMMAND_IDS and self.require_signing:
            if self.answer_refused:
                return True  # refused and counted by ``check`` (which sees the signature block)
            self.refused[f"{'bad_signature' if wrong else 'unsigned'}:{_NAMES[msg_id]}"] += 1
            return False
        return True

    # -------------------------------------------------------------- decisions

    def check(self, msg: Any) -> Decision:
        """Accept or refuse one received message (counted)."""
        mtype = msg.get_type()
        if not needs_signature(msg):
            if mtype not in COMMAND_TYPES:
                return Decision(True, "not_a_command")
            self.accepted[f"read_only:{mtype}"] += 1
            return Decision(True, "read_only")
        if not self.require_signing:
            self.accepted[f"signing_off:{mtype}"] += 1
            return Decision(True, "signing_off")
        if msg.get_signed() if hasattr(msg, "get_signed") else getattr(msg, "_signed", False):
            self.accepted[f"signed:{mtype}"] += 1
            return Decision(True, "signed")
        if self.key is None:
            reason = "no_key"
        else:
            reason = "bad_signature" if _has_signature_block(msg) else "unsigned"
        self.refused[f"{reason}:{mtype}"] += 1
        return Decision(False, reason)

    def feed(self, data: bytes) -> list[Any]:
        """Parse raw bytes; return the commands accepted (others counted).  Never raises.

        Books (balanced for a ``feed``-only authenticator): ``messages`` = ``parse_errors``
        (pymavlink's BAD_DATA: prefix, length, CRC) + ``refusals()`` + accepted +
        ``not_commands``.  A message pymavlink refused through ``allow_unsigned`` comes back as
        BAD_DATA "Invalid signature" and is counted once, as the refusal.  ``internal_errors``
        counts exceptions (a bug in the parser; ``last_error`` says which)."""
        out = []
        try:
            msgs = self._mav.parse_buffer(bytes(data)) or []
        except Exception as exc:  # noqa: BLE001 - policy: never raise, count
            self.internal_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            self._mav.buf, self._mav.buf_index = bytearray(), 0  # drop what choked the parser
            return out
        for m in msgs:
            self.messages += 1
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")):
                    continue  # refused by allow_unsigned (counted there)
                self.parse_errors += 1
                continue
            try:
                if m.get_type() not in COMMAND_TYPES:
                    self.not_commands += 1
                elif self.check(m).accept:
                    out.append(m)
            except Exception as exc:  # noqa: BLE001
                self.internal_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
        return out

    def refusals(self) -> int:
        return sum(self.refused.values())

    def stats(self) -> dict[str, Any]:
        return {"signing": self.require_signing, "accepted": dict(self.accepted),
                "refused": dict(self.refused), "refused_total": self.refusals(),
                "parse_errors": self.parse_errors, "internal_errors": self.internal_errors}


def _has_signature_block(msg: Any) -> bool:
    """MAVLink 2 frame with the 'signed' incompatibility flag (byte 2, bit 0)."""
    try:
        buf = msg.get_msgbuf()
        return len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & 0x01)
    except Exception:  # noqa: BLE001 - a message without a buffer: built locally, unsigned
        return False


def _msg_name(mav: Any, msg_id: int) -> str:
    """The message name in ``mav``'s own dialect (mavutil's may be ardupilotmega)."""
    dialect = sys.modules.get(type(mav).__module__)
    cls = getattr(dialect, "mavlink_map", mavlink2.mavlink_map).get(msg_id)
    return getattr(cls, "msgname", None) or str(msg_id)


class SignedLink:
    """The GCS end of a signed link (``ground_station``, ``archytas fault mavlink --send``):
    ``install(conn)`` signs what ``conn`` sends (MAVLink 2, ``sign_outgoing``) and drops every
    received message without a valid signature, counted by reason and type."""

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != 32:
            raise ValueError("MAVLink signing key must be 32 bytes")
        self.key = key
        self.link_id = link_id
        self.refused: Counter[str] = Counter()
        self._badsig_seen: dict[int, int] = {}

    def install(self, conn: Any) -> None:
        conn.setup_signing(
            self.key,
            sign_outgoing=True,
            allow_unsigned_callback=self.allow_unsigned,
            initial_timestamp=signing_timestamp(),
            link_id=self.link_id,
        )
        harden(conn.mav)

    def allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        bad = mav.signing.badsig_count
        wrong = bad > self._badsig_seen.get(id(mav), 0)
        self._badsig_seen[id(mav)] = bad
        name = _msg_name(mav, msg_id)
        self.refused[f"{'bad_signature' if wrong else 'unsigned'}:{name}"] += 1
        return False

    def refusals(self) -> int:
        return sum(self.refused.values())

    def stats(self) -> dict[str, Any]:
        by_reason: Counter[str] = Counter()
        for k, v in self.refused.items():
            by_reason[k.split(":", 1)[0]] += v
        return {"signing": True, "refused": dict(self.refused), "refused_total": self.refusals(),
                "unsigned": by_reason["unsigned"], "bad_signature": by_reason["bad_signature"]}
