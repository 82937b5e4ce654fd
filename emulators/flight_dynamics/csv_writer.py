"""truth.csv written by a helper process, so that formatting ~50 floats per sample (the node's
biggest per-sample cost) runs on another core than the clock.

The node pipes each encoded TruthState (``contracts.truth`` binary, fixed size) to
``python -m emulators.flight_dynamics.csv_writer PATH``, which decodes it and writes the header
``csv_header()`` and one ``csv_row`` line per sample (byte-identical to csv.writer's output).
It ends at end of input (also when the node dies: no orphan), and only then: it ignores SIGTERM
and SIGINT, which reach it with the node's (the launcher stops a node's whole process group, a
terminal's Ctrl-C the foreground group), so the node, which handles them, closes the pipe after
its last sample and every row is written.  A writer that died anyway is reported by ``close``
(a return code, never a BrokenPipeError).
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

from archytas.contracts.truth import (
    _FORMAT,
    MAGIC,
    TRUTH_SCHEMA_VERSION,
    TruthDecodeError,
    csv_header,
)

_ROOT = str(Path(__file__).resolve().parents[2])


def main(path: str) -> int:
    """Records -> lines.  The struct's flat values are the CSV's columns in order (vectors as three
    float64, bool as uint8 0/1), so each line is ``",".join(map(repr, values))``: the same text
    as ``csv_row`` (tests compare the files)."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_IGN)
    rec = struct.Struct(_FORMAT)
    batch = 256
    src = sys.stdin.buffer
    with open(path, "w", newline="") as fh:
        fh.write(",".join(csv_header()) + "\r\n")
        while True:
            chunk = src.read(rec.size * batch)
            n = len(chunk) // rec.size
            lines = []
            for vals in rec.iter_unpack(chunk[: n * rec.size]):
                if vals[0] != MAGIC or vals[1] != TRUTH_SCHEMA_VERSION:
                    raise TruthDecodeError("bad truth record on the writer's input")
                lines.append(",".join(map(repr, vals[2:])))
            if lines:
                fh.write("\r\n".join(lines) + "\r\n")
            if n < batch:
                break
    return 0


class CsvWriterProcess:
    def __init__(self, path: Path):
        env = dict(os.environ, PYTHONPATH=_ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self._proc = subprocess.Popen(  # noqa: S603 -- this module, sys.executable -m
            [sys.executable, "-P", "-m", "emulators.flight_dynamics.csv_writer", str(path)],
            stdin=subprocess.PIPE,
            env=env,
            bufsize=1 << 20,
        )
        self._w = self._proc.stdin.write  # type: ignore[union-attr]
        self.broken: str | None = None  # why the pipe broke (the writer died), if it did

    @property
    def pid(self) -> int:
        return self._proc.pid

    def write(self, payload: bytes) -> None:
        """Send one record; once the writer has died the rest is dropped (``close`` says so)."""
        if self.broken is not None:
            return
        try:
            self._w(payload)
        except (BrokenPipeError, ValueError) as exc:  # ValueError: the pipe already closed
            self.broken = f"{type(exc).__name__}: {exc}"

    def close(self, timeout_s: float = 60.0) -> int:
        """End of input; returns the writer's exit code (non-zero when rows were lost)."""
        assert self._proc.stdin is not None  # noqa: S101 -- narrows the type; the invariant holds by construction
        try:
            self._proc.stdin.close()
        except BrokenPipeError as exc:  # the buffered tail could not be flushed
            self.broken = self.broken or f"{type(exc).__name__}: {exc}"
        rc = self._proc.wait(timeout_s)
        return rc if rc != 0 or self.broken is None else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
