"""Ctrl-C / the launcher's stop reach the truth.csv writer process with the flight node (same
process group): the writer must outlive them, so the node's last rows are written and its
close() does not die with BrokenPipeError.  Reference: the contract's own CSV (csv_header,
csv_row through csv.writer), compared byte for byte."""

from __future__ import annotations

import csv
import io
import os
import signal
import time

import pytest

from archytas.contracts.truth import TruthState, csv_header, csv_row, encode_truth
from emulators.flight_dynamics.csv_writer import CsvWriterProcess


def _sample(k: int) -> TruthState:
    v = (1.0 * k, 2.0, -3.0)
    return TruthState(
        t_s=0.005 * k, gps_week=2400, gps_tow_s=100.0 + 0.005 * k, lat_rad=0.6, lon_rad=-2.1,
        alt_m=100.0 + k, pos_ecef_m=v, vel_ecef_mps=v, vel_enu_mps=v, ant_lat_rad=0.6,
        ant_lon_rad=-2.1, ant_alt_m=101.0, ant_pos_ecef_m=v, ant_vel_ecef_mps=v, roll_rad=0.01,
        pitch_rad=0.02, yaw_rad=1.5, omega_body_radps=v, specific_force_body_mps2=v,
        accel_enu_mps2=v, airspeed_mps=33.0, elevator_norm=0.1, throttle_norm=0.5,
        on_ground=k == 2, phase=k % 4,
    )


def _want(states) -> str:
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(csv_header())
    for s in states:
        w.writerow(csv_row(s))
    return out.getvalue()


def _started(w: CsvWriterProcess, timeout_s: float = 30.0) -> None:
    """Wait until the writer runs its main: /proc/<pid>/status SigIgn shows SIGTERM and SIGINT
    ignored (proc(5): a hexadecimal mask, bit n-1 for signal n)."""
    want = (1 << (signal.SIGTERM - 1)) | (1 << (signal.SIGINT - 1))
    deadline = time.monotonic() + timeout_s
    while True:
        status = open(f"/proc/{w.pid}/status").read()  # noqa: PTH123
        ign = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("SigIgn")), 16)
        if ign & want == want:
            return
        assert time.monotonic() < deadline, "writer did not start"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_writer_survives_the_stop_signal_and_writes_every_row(tmp_path, sig):
    states = [_sample(k) for k in range(600)]
    path = tmp_path / "truth.csv"
    # GIVEN the writer running, the first rows sent
    w = CsvWriterProcess(path)
    for s in states[:300]:
        w.write(encode_truth(s))
    _started(w)
    # WHEN the stop signal reaches it (as killpg / Ctrl-C deliver it to the node's group)
    os.kill(w.pid, sig)
    time.sleep(0.3)
    # THEN the node can still send its last rows and close cleanly, and every row is there
    for s in states[300:]:
        w.write(encode_truth(s))
    assert w.close() == 0 and w.broken is None
    with open(path, newline="") as fh:
        assert fh.read() == _want(states)


def test_a_writer_that_died_is_reported_by_close_not_raised(tmp_path):
    path = tmp_path / "truth.csv"
    w = CsvWriterProcess(path)
    w.write(encode_truth(_sample(0)))
    _started(w)
    os.kill(w.pid, signal.SIGKILL)
    w._proc.wait(10)
    for k in range(2000):  # more than the pipe and the 1 MiB buffer hold: the pipe breaks
        w.write(encode_truth(_sample(k)))
    assert w.close() != 0
