"""The SocketCAN tier from an ordinary test run (CI) on a host whose kernel has no CAN support.

GIVEN a host without SocketCAN where ``scripts/vcan-uml`` can boot Debian's User-Mode Linux kernel
(Linux; user-mode-linux installed, or root with apt-get to install it on first use),
WHEN the loopback half of the transport comparison runs here and the tests marked ``socketcan``
run inside the guest (vcan0 up, this checkout and the reference run visible at the same paths),
THEN the guest's pytest passes every one of them: none skipped, none failed.

Where vcan0 exists (a host with the vcan module or a CAN adapter) the tier runs directly and this
test skips; so does it when User-Mode Linux cannot run here, with the reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from xml.etree import ElementTree

import pytest

from archytas.app.launcher import REPO_ROOT
from tests.helpers.vcan import vcan_available
from tests.socketcan.test_bench_socketcan import REFERENCE_ENV, run_bench, scenario_file

pytestmark = [pytest.mark.integration, pytest.mark.bench]
VCAN_UML = REPO_ROOT / "scripts" / "vcan-uml"
GUEST_TIMEOUT_S = 1500


def uml_unavailable() -> str | None:
    """Why the tier cannot run in User-Mode Linux here, or None."""
    if vcan_available()[0]:
        return "vcan0 is here: the socketcan tests run directly (pytest -m socketcan)"
    if not sys.platform.startswith("linux"):
        return "User-Mode Linux needs a Linux host"
    if not VCAN_UML.exists():
        return f"{VCAN_UML} is missing"
    if " " in str(REPO_ROOT):
        return "scripts/vcan-uml cannot share a path with spaces"
    if shutil.which("linux.uml") is None and (os.geteuid() != 0 or shutil.which("apt-get") is None):
        return ("Debian's user-mode-linux is not installed and cannot be (needs root and apt-get): "
                "apt-get install user-mode-linux busybox-static can-utils kmod iproute2")
    return None


def _expected_tests() -> int:
    """How many tests the tier holds (collected here, where they skip)."""
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-m",
                          "socketcan", "-p", "no:cacheprovider", "tests/socketcan"],
                         cwd=REPO_ROOT, capture_output=True, text=True, timeout=120).stdout
    per_file = re.findall(r"(?m)^\S+\.py: (\d+)$", out)  # pytest -qq: "path: count" lines
    if per_file:
        return sum(int(n) for n in per_file)
    m = re.search(r"(\d+)(?:/\d+)? tests? (?:collected|selected)", out)
    assert m, out
    return int(m[1])


@pytest.mark.skipif(uml_unavailable() is not None, reason=str(uml_unavailable()))
def test_socketcan_tier_passes_inside_vcan_uml(tmp_path):
    n = _expected_tests()
    ref = tmp_path / "loopback"
    t0 = time.monotonic()
    run_bench(scenario_file(tmp_path), ref, "archytas_loopback")
    t_ref = time.monotonic() - t0
    # the guest has one CPU and the host may be busy: the bench's clock waits longer for READY
    # and for a lagging node than on a host (measured: a 60 s READY wait missed 1 run in 6)
    cmd = [str(VCAN_UML), "env", f"{REFERENCE_ENV}={ref}", f"PYTHONPATH={REPO_ROOT}",
           "ARCHYTAS_READY_TIMEOUT_S=600", "ARCHYTAS_STALL_LIMIT_S=300",
           sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--color=no", "-q", "-s",
           "-rfEs", "-m", "socketcan", f"--basetemp={tmp_path / 'guest'}",
           f"--junitxml={tmp_path / 'guest.xml'}", "tests/socketcan"]
    env = {**os.environ, "VCAN_RW": str(tmp_path), "VCAN_TIMEOUT": str(GUEST_TIMEOUT_S)}
    proc = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                          timeout=GUEST_TIMEOUT_S + 120)
    out = proc.stdout + proc.stderr
    wall = re.search(r"vcan-uml: wall ([\d.]+) s", out)
    print(f"\nloopback reference {t_ref:.1f} s wall on the host; guest "
          f"{wall[1] if wall else '?'} s wall\n" + "\n".join(out.splitlines()[-40:]),
          file=sys.stderr)
    assert proc.returncode == 0, out[-6000:]
    # every test ran and none failed: passed, or an expected failure whose reason the test states
    # (junit: xfailed is a <skipped type="pytest.xfail">, xpassed a plain pass)
    report = ElementTree.parse(tmp_path / "guest.xml")  # noqa: S314 -- our own pytest wrote it
    cases = report.getroot().iter("testcase")
    outcome = {}
    for c in cases:
        kids = [k for k in c if k.tag in ("failure", "error", "skipped")]
        kind = kids[0].tag if kids else "passed"
        if kind == "skipped" and kids[0].get("type") == "pytest.xfail":
            kind = "xfailed"
        outcome[f"{c.get('classname')}.{c.get('name')}"] = kind
    bad = {k: v for k, v in outcome.items() if v not in ("passed", "xfailed")}
    assert len(outcome) == n and not bad, (outcome, n)
