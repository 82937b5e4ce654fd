"""A full disk on the running bench: the run folder on a 2 MB tmpfs fills within seconds; the
run stops with the reason instead of stalling, and what was written before stays readable.

References: errno ENOSPC (POSIX write(2)); the candump log format (can.log, wirelog readers).
Needs mount(2) (root with CAP_SYS_ADMIN); skipped, saying so, where the machine refuses it."""

from __future__ import annotations

import subprocess
import time

import pytest

from archytas.app.launcher import NodeFailed, run
from archytas.wirelog import iter_can_log

pytestmark = [pytest.mark.integration, pytest.mark.bench]


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],  # noqa: S607
                       capture_output=True, text=True, check=False)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)  # noqa: S607


def test_a_full_run_folder_stops_the_run_with_the_reason(small_disk, tmp_path):
    # GIVEN the half-doublet (20 s) whose run folder is a 2 MB file system (the CAN log alone
    # is ~90 kB per sim second)
    out = small_disk / "run"
    # WHEN the bench runs
    t0 = time.monotonic()
    with pytest.raises(NodeFailed) as exc:
        run("half-doublet", out, {"duration_s": 20.0}, progress=False, evaluate=False)
    # THEN it stops within 60 s (not the 120 s stall timeout), the error saying the run
    # folder's file system is full
    assert time.monotonic() - t0 < 60.0
    assert "the run folder's file system is full" in str(exc.value), str(exc.value)
    # AND what was recorded before is readable: the CAN log parses up to its last whole line
    # (the write that failed may have cut the last one)
    text = (out / "can.log").read_text()
    whole = tmp_path / "whole.log"
    whole.write_text(text[: text.rfind("\n") + 1])
    assert sum(1 for _ in iter_can_log(whole)) > 1000
