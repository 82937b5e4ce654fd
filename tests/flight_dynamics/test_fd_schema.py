"""Truth schema v1 round trip on real simulator output, and the node's fast codecs against the
contract's own (archytas/contracts/truth.py is the reference)."""

from __future__ import annotations

import csv
import io
import struct

import pytest

from archytas.contracts.truth import (
    TRUTH_SIZE_BYTES,
    TruthDecodeError,
    csv_header,
    csv_line,
    csv_row,
    decode_truth,
    encode_truth,
    encode_truth_fast,
)


def test_round_trip_of_simulated_truth_is_exact(approach_run):
    for st in approach_run["some"]:
        payload = encode_truth(st)
        assert len(payload) == TRUTH_SIZE_BYTES
        assert decode_truth(payload) == st  # float64 on the wire: bit-exact


def test_node_codecs_equal_the_contract(approach_run):
    for st in approach_run["some"]:
        assert encode_truth_fast(st) == encode_truth(st)
        buf = io.StringIO()
        csv.writer(buf).writerow(csv_row(st))
        assert csv_line(st) == buf.getvalue()
        assert len(csv_row(st)) == len(csv_header())


def test_fast_decode_equals_the_reference_decode(approach_run):
    import dataclasses
    import pickle

    from archytas.contracts.truth import decode_truth_reference, truth_t_s

    for st in approach_run["some"]:
        payload = encode_truth(st)
        fast, ref = decode_truth(payload), decode_truth_reference(payload)
        assert fast == ref == st and hash(fast) == hash(ref) and repr(fast) == repr(ref)
        assert dataclasses.astuple(fast) == dataclasses.astuple(ref)
        assert type(fast.on_ground) is bool and type(fast.gps_week) is int
        assert pickle.loads(pickle.dumps(fast)) == st  # noqa: S301 -- our own bytes
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.t_s = 0.0  # type: ignore[misc]
        assert truth_t_s(payload) == st.t_s


def test_decode_rejects_bad_bytes(approach_run):
    from archytas.contracts.truth import decode_truth_reference, truth_t_s

    good = encode_truth(approach_run["first"])
    for decode in (decode_truth_reference, truth_t_s):
        with pytest.raises(TruthDecodeError, match="bytes"):
            decode(good[:-1])
        with pytest.raises(TruthDecodeError, match="magic"):
            decode(b"XTRU" + good[4:])
        with pytest.raises(TruthDecodeError, match="version"):
            decode(good[:4] + struct.pack("<H", 99) + good[6:])
    with pytest.raises(TruthDecodeError, match="bytes"):
        decode_truth(good[:-1])  # truncated
    with pytest.raises(TruthDecodeError, match="bytes"):
        decode_truth(good + b"\x00")  # trailing byte
    with pytest.raises(TruthDecodeError, match="magic"):
        decode_truth(b"XTRU" + good[4:])
    with pytest.raises(TruthDecodeError, match="version"):
        decode_truth(good[:4] + struct.pack("<H", 99) + good[6:])


def test_writer_process_writes_the_contracts_csv(approach_run, tmp_path):
    """truth.csv from the node's writer process == csv.writer over csv_header/csv_row."""
    from emulators.flight_dynamics.csv_writer import CsvWriterProcess

    states = approach_run["some"]
    w = CsvWriterProcess(tmp_path / "truth.csv")
    for st in states:
        w.write(encode_truth(st))
    assert w.close() == 0
    want = io.StringIO()
    cw = csv.writer(want)
    cw.writerow(csv_header())
    for st in states:
        cw.writerow(csv_row(st))
    with open(tmp_path / "truth.csv", newline="") as fh:
        assert fh.read() == want.getvalue()
