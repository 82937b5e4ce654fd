"""Every file of the kept fuzz corpus (tests/fuzz/corpus/<target>/) through its target's
harness function (bench/fuzz/targets.py) in plain Python: no atheris needed.  A target raises
when its parser is not clean on the input (docs/fuzzing.md: what clean means per target).

Then one regression test per crash the coverage-guided fuzzer found (bench/fuzz/findings.py),
each asserting the clear error (or the counted rejection) the parser gives now."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.fuzz import targets as T
from bench.fuzz.findings import FINDINGS

CORPUS = Path(__file__).parent / "corpus"
FILES = sorted(p for p in CORPUS.glob("*/*") if p.is_file())


def test_the_corpus_is_there_and_small():
    names = {p.parent.name for p in FILES}
    assert names == set(T.TARGETS), sorted(set(T.TARGETS) ^ names)
    assert len(FILES) <= 1000
    assert sum(p.stat().st_size for p in FILES) < 2_000_000


@pytest.mark.parametrize("target", sorted(T.TARGETS))
def test_corpus_replays_clean(target):
    fn = T.TARGETS[target]
    files = [p for p in FILES if p.parent.name == target]
    assert files
    for p in files:
        try:
            fn(p.read_bytes())
        except Exception as exc:  # noqa: BLE001 -- reported with the file that broke it
            pytest.fail(f"{target}: {p.name}: {type(exc).__name__}: {exc}")


def test_every_finding_has_its_regression_test():
    here = {n for n in globals() if n.startswith("test_")}
    for f in FINDINGS:
        assert f["test"] in here, f
        assert f["target"] in T.TARGETS, f


def test_the_input_reader_is_total():
    inp = T.Input(b"\x01")
    assert inp.u(1) == 1 and inp.u(4) == 0 and inp.take(3) == b"" and inp.f64() == 0.0


# ------------------------------------------------------------------ regressions (one per finding)


def test_rtcm_msm7_satellite_mask_bit_without_a_gps_prn_is_bad_field():
    from archytas.contracts.rtcm3 import RtcmDecoder

    # found by atheris (target rtcm3): a CRC-valid 1077 whose satellite mask has bit 64 set;
    # pyrtcm names that satellite "N/A" and int("N/A") raised ValueError inside the decoder
    # (counted under the catch-all parse_error)
    frame = bytes.fromhex(
        "d300334350000000000000375e00000000000000800080140000000080240400004600000000009f00"
        "00000000a3f49300ef00008d0200ac1e")
    d = RtcmDecoder()
    assert d.feed(frame) is None
    assert d.rejected == {"bad_field": 1} and d.accepted == 0
    d._feed(frame)  # the decoder itself no longer raises (feed's catch-all is not needed)
    assert d.rejected == {"bad_field": 2}


def test_scenario_file_not_utf8_is_a_config_error(tmp_path):
    from archytas.scenario import ConfigError, load_scenario

    # found by the scenario target's first run: a byte that is not UTF-8 (0xAE) escaped from
    # load_scenario as UnicodeDecodeError (Path.read_text), not ConfigError
    p = tmp_path / "bad.toml"
    p.write_bytes(b"\xae[time]\nduration_s = 10\n")
    with pytest.raises(ConfigError, match="bad.toml: not UTF-8 text"):
        load_scenario(str(p))


def test_can_log_not_utf8_is_a_wire_log_error(tmp_path):
    from archytas.wirelog import WireLogError, iter_can_log

    # found by the wirelog target's first run: iter_can_log let UnicodeDecodeError out
    p = tmp_path / "can.log"
    p.write_bytes(b"(1.000000) can0 101#\x85\n")
    with pytest.raises(WireLogError, match="not candump text"):
        list(iter_can_log(p))


@pytest.mark.parametrize("line", [
    "(1.000000) can0 101#00 11 T",  # too many fields: ValueError "too many values to unpack"
    "(1.0000A0) can0 101#0011",  # timestamp not a number
    "(1.000000) can0 101#0-R1",  # data not hex
    "(1.000000) can0 1010011",  # no '#'
    "(1.000000) can0 1.5#0011",  # id not hex
    "(1.000000) can0 101#R000CAFE",  # remote frame dlc not a number
    "(1.000000) can0 101##B0011",  # FD flags not a number
])
def test_can_log_line_python_can_cannot_read_is_a_wire_log_error(tmp_path, line):
    from archytas.wirelog import WireLogError, iter_can_log

    # found by the wirelog target (can.log mode): python-can's CanutilsLogReader raises bare
    # ValueError ("too many values to unpack", "invalid literal for int()...") on such lines
    p = tmp_path / "can.log"
    p.write_text("(1.000000) can0 101#0011223344556677 R\n" + line + "\n")
    with pytest.raises(WireLogError, match="not a candump -L line"):
        list(iter_can_log(p))


def test_rinex3_short_epoch_line_is_a_rinex_error():
    from archytas.gnss.constellation import RinexError, load_rinex_nav

    # found by atheris (target almanac): a RINEX 3 GPS record whose epoch line has five fields
    # where six belong ("G07 2026 05 31 00  2000 ..."): IndexError out of load_rinex_nav
    head = ("     3.04           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE\n"
            + " " * 60 + "END OF HEADER\n")
    rec = "G07 2026 05 31 00  2000 2.753065940000000000D+00\n" + "     0.0\n" * 7
    with pytest.raises(RinexError, match="RINEX navigation record at data line 1"):
        load_rinex_nav(head + rec)


@pytest.mark.parametrize("text", [
    "ID: inf\nSQRT(A)  (m 1/2): 5153.6\n",  # int(inf): OverflowError
    "ID: nan\nSQRT(A)  (m 1/2): 5153.6\n",  # int(nan): ValueError without the record
])
def test_yuma_record_with_a_non_finite_id_is_a_value_error(text):
    from archytas.gnss.constellation import load_yuma

    with pytest.raises(ValueError, match="YUMA almanac: record"):
        load_yuma(text, 2300)


def test_rinex_header_version_not_a_number_is_a_rinex_error():
    from archytas.gnss.constellation import RinexError, load_rinex_nav

    with pytest.raises(RinexError, match="version"):
        load_rinex_nav("     x.11           N\n" + " " * 60 + "END OF HEADER\n")
