"""Wire logs of the run folder: the writers the recorder uses and the readers replay uses (shared
core, so that the ground station's recorder and the nav computer's replay both import it).

One module so that what is written is exactly what is read (the recorders ARE the replay's
input).  Every file holds the bytes as they crossed the wire, nothing added:

| file | writer | reader |
| --- | --- | --- |
| ``truth.bin`` | ``TruthBinWriter`` | ``iter_truth_bin`` (raw), ``read_truth_bin`` (decoded) |
| ``rover.ubx`` | ``FrameLogWriter`` | ``iter_ubx_frames`` |
| ``base.rtcm3`` | ``FrameLogWriter`` | ``iter_rtcm_frames`` |
| ``can.log`` | ``CanLogWriter`` | ``iter_can_log`` |

- ``truth.bin``: length-prefixed TruthState v1 payloads: ``uint32 LE length`` + payload;
- ``rover.ubx``: concatenated UBX frames (``B5 62 class id len16 payload ck_a ck_b``);
- ``base.rtcm3``: concatenated RTCM 3 frames (``D3 len10 payload CRC-24Q``);
- ``can.log``: ``candump -L`` text via python-can's ``CanutilsLogWriter``; timestamp = sample
  time (GPS s).

Writers append (a restarted recorder continues its logs; nothing recorded earlier is lost).  A
process killed mid-write can leave an incomplete last record (buffered bytes flushed part-way):
on opening, that torn tail (an incomplete length-prefixed truth record, a UBX or RTCM frame
whose declared length runs past the end, a candump line without its newline) is moved, bytes
unchanged, to ``<file>.torn-<k>`` so that the log stays a clean sequence of whole records;
``torn_tail_bytes`` says how many.

The frame readers split a stream by the protocol's own framing and check each frame's checksum
(UBX Fletcher-8, RTCM CRC-24Q, through pyubx2/pyrtcm helpers).  Error policy (pyubx2's habit):
``errors="raise"`` (default) raises ``WireLogError`` at the first bad frame; ``"skip"`` resyncs
on the next sync byte and counts what it skipped in ``ReadStats``.
"""

from __future__ import annotations

import io
import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import can
from pyrtcm.rtcmhelpers import calc_crc24q
from pyubx2 import calc_checksum

from archytas.contracts.truth import TruthState, decode_truth

TRUTH_BIN = "truth.bin"
ROVER_UBX = "rover.ubx"
BASE_RTCM3 = "base.rtcm3"
CAN_LOG = "can.log"
CAN_LOG_CHANNEL = "can0"  # interface name written into can.log (candump needs a plain name)

_LEN = struct.Struct("<I")
UBX_SYNC = b"\xb5\x62"
RTCM_PREAMBLE = 0xD3


class WireLogError(ValueError):
    """A wire log is truncated or holds a frame whose framing or checksum is wrong."""


@dataclass
class ReadStats:
    """Filled by a reader when ``errors="skip"``: what did not parse."""

    frames: int = 0
    bad_frames: int = 0
    skipped_bytes: int = 0
    truncated_tail_bytes: int = 0


# ---------------------------------------------------------------- writers


def _whole_truth_records(buf: bytes) -> int:
    """Length of the prefix of ``buf`` made of whole length-prefixed records."""
    i = 0
    while i + _LEN.size <= len(buf):
        (n,) = _LEN.unpack_from(buf, i)
        if i + _LEN.size + n > len(buf):
            break
        i += _LEN.size + n
    return i


def _whole_frames(buf: bytes, sync: bytes, header: int, length, overhead: int, ok) -> int:
    """Length of ``buf`` without an incomplete final frame.  Walks the stream as the readers do:
    a complete frame with a good checksum is skipped whole; any other byte (a garbage fault's
    bytes crossed the wire too) is kept and the walk resyncs one byte on.  A candidate frame
    whose header or declared length runs past the end is a torn tail only if no complete good
    frame starts after it."""
    i, n = 0, len(buf)
    cut: int | None = None
    while i < n:
        j = buf.find(sync, i)
        if j < 0:
            break
        end = j + header + length(buf, j) + overhead if j + header <= n else n + 1
        if end > n:
            if cut is None:
                cut = j
            i = j + 1
            continue
        if ok(buf[j:end]):
            cut = None  # a good frame after a candidate: that candidate was not a frame start
            i = end
        else:
            i = j + 1
    if cut is None and len(sync) == 2 and buf[-1:] == sync[:1]:
        return n - 1  # a final byte that begins a two-byte sync is a torn header
    return n if cut is None else cut


def _ubx_len(buf: bytes, j: int) -> int:
    return int.from_bytes(buf[j + 4 : j + 6], "little")


def _rtcm_len(buf: bytes, j: int) -> int:
    return ((buf[j + 1] & 0x03) << 8) | buf[j + 2]


def _whole_lines(buf: bytes) -> int:
    return buf.rfind(b"\n") + 1


def _cut_torn_tail(path: Path, whole) -> int:
    """Move an incomplete final record of ``path`` to ``<path>.torn-<k>``; returns its size."""
    try:
        buf = path.read_bytes()
    except FileNotFoundError:
        return 0
    keep = whole(buf)
    if keep >= len(buf):
        return 0
    k = 1
    while (side := path.with_name(f"{path.name}.torn-{k}")).exists():
        k += 1
    side.write_bytes(buf[keep:])
    with open(path, "r+b") as f:
        f.truncate(keep)
    return len(buf) - keep


def _open_log(path: Path, whole) -> tuple[BinaryIO, int]:
    torn = _cut_torn_tail(path, whole)
    return open(path, "ab"), torn


class TruthBinWriter:
    """``truth.bin``: each truth payload as received, prefixed by its length (uint32 LE).
    Appends to an existing log (module doc)."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self._f, self.torn_tail_bytes = _open_log(self.path, _whole_truth_records)
        self.samples = 0
        self.bytes = 0

    def write(self, payload: bytes) -> None:
        self._f.write(_LEN.pack(len(payload)))
        self._f.write(payload)
        self.samples += 1
        self.bytes += _LEN.size + len(payload)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> TruthBinWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class FrameLogWriter:
    """``rover.ubx`` / ``base.rtcm3``: frames concatenated byte for byte (the receiver's stream).
    Appends to an existing log; ``protocol`` ("ubx" | "rtcm3", default from the file name) says
    how a torn final frame is recognised (module doc)."""

    def __init__(self, path: Path | str, protocol: str | None = None):
        self.path = Path(path)
        proto = protocol or ("rtcm3" if self.path.suffix == ".rtcm3" else "ubx")
        if proto == "ubx":
            def whole(b: bytes) -> int:
                return _whole_frames(b, UBX_SYNC, 6, _ubx_len, 2, ubx_frame_ok)
        elif proto == "rtcm3":
            def whole(b: bytes) -> int:
                return _whole_frames(b, bytes([RTCM_PREAMBLE]), 3, _rtcm_len, 3, rtcm_frame_ok)
        else:
            raise ValueError(f"frame log protocol {proto!r}: expected 'ubx' or 'rtcm3'")
        self._f, self.torn_tail_bytes = _open_log(self.path, whole)
        self.frames = 0
        self.bytes = 0

    def write(self, frame: bytes) -> None:
        self._f.write(frame)
        self.frames += 1
        self.bytes += len(frame)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> FrameLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class CanLogWriter:
    """``can.log`` in ``candump -L`` format through python-can's ``CanutilsLogWriter``.

    The frame's own ``timestamp`` (the IMU sample time in GPS seconds) is written, so the log
    replays on measurement time.  The interface name is ``channel`` (default ``can0``) whatever
    transport carried the frame, since candump's format wants a plain interface name.
    """

    def __init__(self, path: Path | str, channel: str = CAN_LOG_CHANNEL):
        self.path = Path(path)
        self.channel = channel
        self.torn_tail_bytes = _cut_torn_tail(self.path, _whole_lines)
        self._start_bytes = self.path.stat().st_size if self.path.exists() else 0
        self._w = can.io.CanutilsLogWriter(str(self.path), channel=channel, append=True)
        self.frames = 0

    def write(self, msg: can.Message) -> None:
        m = can.Message(
            timestamp=msg.timestamp,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            dlc=msg.dlc,
            data=msg.data,
            channel=self.channel,
            is_rx=True,
        )
        self._w.on_message_received(m)
        self.frames += 1

    def flush(self) -> None:
        self._w.file.flush()

    @property
    def bytes(self) -> int:
        """Bytes this writer added (the log may hold an earlier process's before them)."""
        self.flush()
        return self.path.stat().st_size - self._start_bytes

    def close(self) -> None:
        self._w.stop()

    def __enter__(self) -> CanLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------- readers


def _read_bytes(src: Path | str | bytes) -> bytes:
    if isinstance(src, (bytes, bytearray, memoryview)):
        return bytes(src)
    return Path(src).read_bytes()


def iter_truth_bin(src: Path | str | bytes) -> Iterator[bytes]:
    """Raw truth payloads of ``truth.bin`` in recorded order (raises on a truncated record)."""
    buf = _read_bytes(src)
    i = 0
    while i < len(buf):
        if i + _LEN.size > len(buf):
            raise WireLogError(f"truth.bin truncated in a length prefix at byte {i}")
        (n,) = _LEN.unpack_from(buf, i)
        i += _LEN.size
        if i + n > len(buf):
            raise WireLogError(f"truth.bin truncated: record at byte {i - 4} wants {n} bytes")
        yield buf[i : i + n]
        i += n


def read_truth_bin(src: Path | str | bytes) -> list[TruthState]:
    """Decoded truth samples of ``truth.bin`` (``contracts.truth.decode_truth`` on each)."""
    return [decode_truth(p) for p in iter_truth_bin(src)]


def _check_policy(errors: str) -> None:
    if errors not in ("raise", "skip"):
        raise ValueError(f"errors={errors!r}; allowed: raise, skip")


def ubx_frame_ok(frame: bytes) -> bool:
    """Sync, length and Fletcher-8 checksum of one UBX frame (u-blox protocol spec 3.4)."""
    if len(frame) < 8 or frame[:2] != UBX_SYNC:
        return False
    (n,) = struct.unpack_from("<H", frame, 4)
    if len(frame) != 8 + n:
        return False
    return calc_checksum(frame[2 : 6 + n]) == frame[6 + n : 8 + n]


def iter_ubx_frames(src: Path | str | bytes, errors: str = "raise",
                    stats: ReadStats | None = None) -> Iterator[bytes]:
    """Split a UBX stream (``rover.ubx``) into frames, checksum checked; yields whole frames."""
    _check_policy(errors)
    st = stats if stats is not None else ReadStats()
    buf = _read_bytes(src)
    i, n_buf = 0, len(buf)
    while i < n_buf:
        if buf[i : i + 2] != UBX_SYNC:
            if errors == "raise":
                raise WireLogError(f"rover.ubx: no UBX sync at byte {i}")
            j = buf.find(UBX_SYNC, i + 1)
            j = n_buf if j < 0 else j
            st.skipped_bytes += j - i
            i = j
            continue
        if i + 6 > n_buf:
            if errors == "raise":
                raise WireLogError(f"rover.ubx: truncated header at byte {i}")
            st.truncated_tail_bytes += n_buf - i
            return
        (n,) = struct.unpack_from("<H", buf, i + 4)
        end = i + 8 + n
        if end > n_buf:
            if errors == "raise":
                raise WireLogError(f"rover.ubx: frame at byte {i} truncated ({n} byte payload)")
            j = buf.find(UBX_SYNC, i + 1)  # a false sync (or a real truncated tail)?
            if j < 0:
                st.truncated_tail_bytes += n_buf - i
                return
            st.skipped_bytes += j - i
            i = j
            continue
        frame = buf[i:end]
        if calc_checksum(frame[2 : 6 + n]) != frame[6 + n :]:
            if errors == "raise":
                raise WireLogError(f"rover.ubx: bad checksum in frame at byte {i}")
            st.bad_frames += 1
            st.skipped_bytes += 2
            i += 2
            continue
        st.frames += 1
        yield frame
        i = end


def rtcm_frame_ok(frame: bytes) -> bool:
    """Preamble, length and CRC-24Q of one RTCM 3 frame (RTCM 10403.x, transport layer)."""
    if len(frame) < 6 or frame[0] != RTCM_PREAMBLE:
        return False
    n = ((frame[1] & 0x03) << 8) | frame[2]
    if len(frame) != 6 + n:
        return False
    return calc_crc24q(frame) == 0


def iter_rtcm_frames(src: Path | str | bytes, errors: str = "raise",
                     stats: ReadStats | None = None) -> Iterator[bytes]:
    """Split an RTCM 3 stream (``base.rtcm3``) into frames, CRC-24Q checked."""
    _check_policy(errors)
    st = stats if stats is not None else ReadStats()
    buf = _read_bytes(src)
    i, n_buf = 0, len(buf)
    while i < n_buf:
        if buf[i] != RTCM_PREAMBLE:
            if errors == "raise":
                raise WireLogError(f"base.rtcm3: no RTCM 3 preamble at byte {i}")
            j = buf.find(bytes([RTCM_PREAMBLE]), i + 1)
            j = n_buf if j < 0 else j
            st.skipped_bytes += j - i
            i = j
            continue
        if i + 3 > n_buf:
            if errors == "raise":
                raise WireLogError(f"base.rtcm3: truncated header at byte {i}")
            st.truncated_tail_bytes += n_buf - i
            return
        n = ((buf[i + 1] & 0x03) << 8) | buf[i + 2]
        end = i + 6 + n
        if end > n_buf:
            if errors == "raise":
                raise WireLogError(f"base.rtcm3: frame at byte {i} truncated ({n} byte payload)")
            j = buf.find(bytes([RTCM_PREAMBLE]), i + 1)  # a false preamble, or the real tail?
            if j < 0:
                st.truncated_tail_bytes += n_buf - i
                return
            st.skipped_bytes += j - i
            i = j
            continue
        frame = buf[i:end]
        if calc_crc24q(frame) != 0:  # CRC over header+payload+CRC is zero for a good frame
            if errors == "raise":
                raise WireLogError(f"base.rtcm3: bad CRC-24Q in frame at byte {i}")
            st.bad_frames += 1
            st.skipped_bytes += 1
            i += 1
            continue
        st.frames += 1
        yield frame
        i = end


# One classic (non-FD, non-remote) data frame of ``candump -L``: ``(ts) iface ID#HEX [R|T]``, the
# identifier 3 hex digits (standard) or 8 (extended, none of the EXT/RTR/ERR flag bits 29-31 set:
# first digit 0 or 1), the data whole bytes.  Every other line
# (remote / error / CAN-FD frames, odd spacing, odd hex) goes to python-can's own parser.
_CANDUMP_LINE = re.compile(
    r"^\(([0-9]+(?:\.[0-9]*)?)\) ([^\s()#]+) "
    r"([0-9A-Fa-f]{3}|[01][0-9A-Fa-f]{7})#((?:[0-9A-Fa-f]{2})*)"
    r"(?: ([RTrt]))?\r?$",
    re.MULTILINE,
)
# python-can's Message slots that the fast path fills; any other layout -> the constructor
_MESSAGE_SLOTS = frozenset({
    "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel",
    "is_fd", "is_rx", "bitrate_switch", "error_state_indicator", "data", "dlc",
})
_FAST_MESSAGE = _MESSAGE_SLOTS == (set(getattr(can.Message, "__slots__", ())) - {"__weakref__"})
CAN_LOG_CHUNK_BYTES = 1 << 20


def _slow_lines(text: str) -> list[can.Message]:
    """python-can's ``CanutilsLogReader`` on some lines (the reference parser).  A line it
    cannot read raises ``WireLogError`` naming the line (found by fuzzing: python-can's own
    ValueError / IndexError escaped with messages such as "too many values to unpack")."""
    try:
        return list(can.io.CanutilsLogReader(io.StringIO(text)))
    except (ValueError, IndexError, TypeError, OverflowError) as exc:
        raise WireLogError(f"can.log: not a candump -L line: {text.strip()[:80]!r} "
                           f"({type(exc).__name__}: {exc})") from None


def _message(ts: str, chan: int | str, cid: str, data: str, rt: str) -> can.Message:
    d = bytearray.fromhex(data)
    if not _FAST_MESSAGE:
        return can.Message(timestamp=float(ts), arbitration_id=int(cid, 16),
                           is_extended_id=len(cid) > 3, is_rx=rt not in ("T", "t"), dlc=len(d),
                           data=d, channel=chan)
    m = can.Message.__new__(can.Message)  # the constructor's assignments, without its call cost
    m.timestamp = float(ts)
    m.arbitration_id = int(cid, 16)
    m.is_extended_id = len(cid) > 3
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = chan
    m.is_fd = False
    m.is_rx = rt not in ("T", "t")
    m.bitrate_switch = False
    m.error_state_indicator = False
    m.data = d
    m.dlc = len(d)
    return m


def _fast_messages(text: str) -> list[can.Message]:
    """Messages of the whole lines ``text``: the regular expression where a line is an ordinary
    data frame, python-can's parser for the others, file order kept.  Each Message equals what
    ``CanutilsLogReader`` makes of the line (``Message.equals``, channel and direction included)."""
    found = _CANDUMP_LINE.findall(text)
    n_lines = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
    channels: dict[str, int | str] = {}

    def chan(ch: str) -> int | str:
        c = channels.get(ch)
        if c is None:
            c = channels[ch] = int(ch) if ch.isdigit() else ch
        return c

    if len(found) == n_lines:
        if not _FAST_MESSAGE:
            return [_message(ts, chan(ch), cid, data, rt) for ts, ch, cid, data, rt in found]
        # the common case, inlined (this loop is most of a replay's parsing cost)
        msg_cls = can.Message
        new = msg_cls.__new__
        fromhex = bytearray.fromhex
        out_fast = []
        append = out_fast.append
        last_ch, last_chan = None, None
        last_ts, last_t = None, 0.0  # the frames of one IMU sample share their timestamp
        ids: dict[str, int] = {}
        for ts, ch, cid, data, rt in found:
            if ch != last_ch:
                last_ch, last_chan = ch, chan(ch)
            if ts != last_ts:
                last_ts, last_t = ts, float(ts)
            fid = ids.get(cid)
            if fid is None:
                fid = ids[cid] = int(cid, 16)
            m = new(msg_cls)
            m.timestamp = last_t
            m.arbitration_id = fid
            m.is_extended_id = len(cid) > 3
            m.is_remote_frame = False
            m.is_error_frame = False
            m.channel = last_chan
            m.is_fd = False
            m.is_rx = rt != "T" and rt != "t"
            m.bitrate_switch = False
            m.error_state_indicator = False
            m.data = d = fromhex(data)
            m.dlc = len(d)
            append(m)
        return out_fast
    out: list[can.Message] = []  # some line is not ordinary: line by line
    for line in text.splitlines():
        m = _CANDUMP_LINE.fullmatch(line)
        if m is not None:
            ts, ch, cid, data, rt = m.groups(default="")
            out.append(_message(ts, chan(ch), cid, data, rt))
        elif line.strip():
            out.extend(_slow_lines(line))
    return out


def iter_can_log(src: Path | str, chunk_bytes: int = CAN_LOG_CHUNK_BYTES) -> Iterator[can.Message]:
    """CAN frames of a ``candump -L`` log, in file order; ``timestamp`` is the sample time in GPS
    seconds (microsecond resolution of the format).

    The same Messages as python-can's ``CanutilsLogReader`` (tests/ground_station prove it on the
    same file), about 3x faster: the file is read in chunks of whole lines and ordinary data
    frames are parsed by one regular expression per chunk; anything else goes line by line to
    python-can's parser.  A file that is not candump text (not UTF-8, a line python-can cannot
    read) raises ``WireLogError``."""
    with open(src, encoding="utf-8", newline="") as f:
        tail = ""
        while True:
            try:
                block = f.read(chunk_bytes)
            except UnicodeDecodeError as exc:  # found by fuzzing: escaped as UnicodeDecodeError
                raise WireLogError(f"can.log: not candump text (UTF-8): {exc}") from None
            if not block:
                break
            block = tail + block
            cut = block.rfind("\n")
            if cut < 0:
                tail = block
                continue
            tail = block[cut + 1:]
            yield from _fast_messages(block[: cut + 1])
        if tail.strip():
            yield from _fast_messages(tail)


def write_frames(path: Path | str, frames: Iterable[bytes]) -> int:
    """Convenience for tests and tools: write frames to a new frame log, return the count."""
    Path(path).unlink(missing_ok=True)
    with FrameLogWriter(path) as w:
        for f in frames:
            w.write(f)
        return w.frames
