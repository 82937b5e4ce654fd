"""Files a process leaves in the run folder, written so that nothing recorded is lost.

- ``write_atomic(path, data)``: the whole file or the old one, never half of one: a temporary
  file in the same folder, written, flushed, ``fsync``ed, renamed over ``path`` (``os.replace``
  is atomic on POSIX), then the folder ``fsync``ed so the rename survives a power cut.  A full
  disk or any other OS error raises ``RunFileError`` naming the file and the errno (ENOSPC: "disk
  full"), and leaves no temporary behind.
- ``write_json_atomic(path, obj)``: the same for a JSON document (reports).
- ``strict_json(obj)`` / ``dumps_strict(obj)``: JSON that a browser's ``JSON.parse`` reads
  (RFC 8259 has no NaN or Infinity): non-finite numbers become ``null``.
- ``open_append(path)``: a log a restarted process continues instead of truncating.
- ``on_stop_signals(event)``: SIGTERM handled like SIGINT (both set ``event``), so a node stopped
  by the launcher, compose or Ctrl-C ends its loop and still writes its report.
"""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class RunFileError(OSError):
    """A run-folder file could not be written (the message names it and says why)."""


def describe_os_error(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "disk full (ENOSPC)"
    if exc.errno == errno.EDQUOT:
        return "disk quota exceeded (EDQUOT)"
    name = errno.errorcode.get(exc.errno or 0, "")
    return f"{exc.strerror or exc} ({name})" if name else str(exc)


def fsync_dir(folder: Path) -> None:
    """Make a rename or a new file in ``folder`` durable (not every file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path | str, data: bytes | str, mode: int = 0o644) -> Path:
    """Replace ``path`` by ``data`` atomically and durably (module doc).  ``mode``: the new
    file's permissions, set on the temporary before any byte is written."""
    path = Path(path)
    payload = data.encode() if isinstance(data, str) else bytes(data)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        try:
            os.fchmod(fd, mode)
            view = memoryview(payload)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise RunFileError(exc.errno, f"cannot write {path}: {describe_os_error(exc)}") from exc
    fsync_dir(path.parent)
    return path


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float as None, tuples as lists, numpy scalars and arrays as
    Python numbers and lists, dict keys as strings."""
    if obj is None or isinstance(obj, (bool, str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [strict_json(v) for v in obj]
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return strict_json(tolist())
    try:
        return strict_json(float(obj))
    except (TypeError, ValueError):
        return str(obj)


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """RFC 8259 JSON (no NaN / Infinity: they are null)."""
    return json.dumps(strict_json(obj), allow_nan=False, **kwargs)


def write_json_atomic(path: Path | str, obj: Any, *, strict: bool = False) -> Path:
    """A report: indented, sorted keys, atomic.  ``strict``: non-finite numbers as null (else
    as Python's NaN / Infinity, which ``json.loads`` reads back)."""
    text = (dumps_strict(obj, indent=2, sort_keys=True) if strict
            else json.dumps(obj, indent=2, sort_keys=True, default=_number))
    return write_atomic(path, text + "\n")


def _number(x: Any) -> Any:
    tolist = getattr(x, "tolist", None)
    if callable(tolist):
        return tolist()
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


def open_append(path: Path | str) -> IO[bytes]:
    """A binary log opened for appending (created if absent): a restarted writer continues the
    file, what an earlier process recorded stays."""
    return open(path, "ab")


def on_stop_signals(event: threading.Event,
                    signals: tuple[int, ...] = STOP_SIGNALS) -> Callable[[], None]:
    """Set ``event`` on SIGTERM and SIGINT (main thread only; elsewhere nothing is installed).
    Returns a function restoring the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {s: signal.getsignal(s) for s in signals}
    for s in signals:
        signal.signal(s, lambda *_: event.set())

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)

    return restore


@contextmanager
def stop_on_signals(event: threading.Event | None = None) -> Iterator[threading.Event]:
    """``with stop_on_signals() as stop:`` -- SIGTERM / SIGINT set ``stop`` inside the block."""
    ev = event if event is not None else threading.Event()
    restore = on_stop_signals(ev)
    try:
        yield ev
    finally:
        restore()


def failure_marker(run_dir: Path | str, what: str, detail: str) -> Path:
    """``RUN/FAILED``: a run that did not complete says so in a file of its own (also when
    report.json could not be written), with the reason."""
    return write_atomic(Path(run_dir) / "FAILED", f"{what}\n{detail}\n")
