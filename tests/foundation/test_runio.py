"""Run-folder files: atomic replacement, a full disk reported as such, strict JSON, append, and
SIGTERM handled like SIGINT.  Reference: POSIX rename(2) (atomic replacement within one file
system) and RFC 8259 (no NaN / Infinity in JSON)."""

from __future__ import annotations

import errno
import json
import os
import signal
import threading

import pytest

from archytas import runio


def test_write_atomic_replaces_whole_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "reports" / "node.json"
    runio.write_json_atomic(p, {"a": 1})
    runio.write_json_atomic(p, {"a": 2, "nan": float("nan")})
    assert json.loads(p.read_text()) == {"a": 2, "nan": pytest.approx(float("nan"), nan_ok=True)}
    assert [q.name for q in p.parent.iterdir()] == ["node.json"]
    runio.write_json_atomic(p, {"nan": float("nan")}, strict=True)
    assert json.loads(p.read_text()) == {"nan": None}


def test_disk_full_is_an_error_naming_the_file_and_the_old_file_stays(tmp_path, monkeypatch):
    # GIVEN a report already written
    p = tmp_path / "report.json"
    runio.write_json_atomic(p, {"old": True})

    # WHEN the disk is full during the next write (ENOSPC from write(2))
    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(runio.os, "write", full)
    with pytest.raises(runio.RunFileError, match=r"report\.json: disk full \(ENOSPC\)") as exc:
        runio.write_json_atomic(p, {"new": True})
    monkeypatch.undo()
    # THEN the error is an OSError with ENOSPC, the old report is whole, no temporary is left
    assert exc.value.errno == errno.ENOSPC
    assert json.loads(p.read_text()) == {"old": True}
    assert [q.name for q in tmp_path.iterdir()] == ["report.json"]


def test_write_atomic_sets_the_mode_before_writing(tmp_path):
    p = runio.write_atomic(tmp_path / "secret", b"x", mode=0o600)
    assert p.stat().st_mode & 0o777 == 0o600


def test_open_append_keeps_what_was_there(tmp_path):
    p = tmp_path / "wire.log"
    with runio.open_append(p) as f:
        f.write(b"first")
    with runio.open_append(p) as f:
        f.write(b"second")
    assert p.read_bytes() == b"firstsecond"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_set_the_stop_event_and_handlers_are_restored(sig):
    before = signal.getsignal(sig)
    with runio.stop_on_signals() as stop:
        os.kill(os.getpid(), sig)
        assert stop.wait(2.0)
    assert signal.getsignal(sig) == before


def test_no_handler_installed_off_the_main_thread():
    out = []
    ev = threading.Event()
    t = threading.Thread(target=lambda: out.append(runio.on_stop_signals(ev)))
    before = signal.getsignal(signal.SIGTERM)
    t.start()
    t.join()
    assert signal.getsignal(signal.SIGTERM) == before and callable(out[0])
