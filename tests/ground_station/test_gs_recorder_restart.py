"""The recorder in-process (no bus): a restart appends to every wire log; a write that fails
(a full disk) stops it with the reason instead of leaving the bench in a lockstep stall.
Reference: the wirelog readers (what is read back is what was written) and errno ENOSPC."""

from __future__ import annotations

import errno
from dataclasses import dataclass

import can

from archytas import wirelog
from archytas.contracts.truth import encode_truth
from archytas.node import NodeContext
from archytas.scenario import load_scenario
from ground_station.recorder import Recorder


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    payload: _Payload


def _sample(b: bytes) -> _Sample:
    return _Sample(_Payload(b))


class _Client:
    def __init__(self) -> None:
        self.acked: list[float] = []

    def ack(self, t: float, force: bool = False) -> None:
        self.acked.append(t)


def _ctx(run_dir) -> NodeContext:
    return NodeContext("recorder", load_scenario("half-doublet"), run_dir, "tcp/127.0.0.1:1", True)


def test_a_restarted_recorder_appends_to_every_wire_log(tmp_path, truth_sample):
    ubx = bytes.fromhex("b5620107") + bytes(2) + bytes.fromhex("0819")  # NAV-PVT, empty payload
    can_msg = can.Message(timestamp=1.0e9, arbitration_id=0x170, is_extended_id=False,
                          data=bytes(8))
    for run in range(2):  # GIVEN a recorder, killed, WHEN it is started again on the folder
        rec = Recorder(_ctx(tmp_path))
        rec.on_truth(_sample(encode_truth(truth_sample(run))))
        rec.on_ubx(_sample(ubx))
        rec.can.write(can_msg)
        rep = rec.close()
        assert rep["wires"]["truth"]["samples"] == 1 and "write_error" not in rep
    # THEN the samples of both processes are in the logs, in order
    got = wirelog.read_truth_bin(tmp_path / wirelog.TRUTH_BIN)
    assert [s.t_s for s in got] == [truth_sample(0).t_s, truth_sample(1).t_s]
    assert (tmp_path / wirelog.ROVER_UBX).read_bytes() == ubx * 2
    assert len(list(wirelog.iter_can_log(tmp_path / wirelog.CAN_LOG))) == 2


def test_disk_full_stops_the_recorder_with_the_reason_and_the_sample_is_not_acked(
        tmp_path, truth_sample):
    rec = Recorder(_ctx(tmp_path))
    client = _Client()
    rec.client = client
    rec.on_truth(_sample(encode_truth(truth_sample(0))))
    assert client.acked == [truth_sample(0).t_s]

    def full(payload: bytes) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    # WHEN the disk fills up
    rec.truth.write = full  # type: ignore[method-assign]
    rec.on_truth(_sample(encode_truth(truth_sample(1))))
    # THEN the recorder stops, says why, and did not ack what it could not record
    assert rec.stop.is_set()
    assert client.acked == [truth_sample(0).t_s]
    rep = rec.close()
    assert rep["write_error"] == "truth.bin: disk full (ENOSPC)"
