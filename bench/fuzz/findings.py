"""Crashes the fuzzer found and that are fixed: one row per finding, its regression test in
tests/fuzz/test_corpus_replay.py (the report bench/results/fuzz.md lists them per target)."""

from __future__ import annotations

FINDINGS: list[dict[str, str]] = [
    {"target": "rtcm3", "what": "MSM satellite mask bit with no GPS PRN: ValueError "
     "int('N/A') in the decoder -> rejected as bad_field",
     "fix": "archytas/contracts/rtcm3/decoder.py",
     "test": "test_rtcm_msm7_satellite_mask_bit_without_a_gps_prn_is_bad_field"},
    {"target": "scenario", "what": "TOML file not UTF-8: UnicodeDecodeError out of "
     "load_scenario -> ConfigError",
     "fix": "archytas/scenario.py",
     "test": "test_scenario_file_not_utf8_is_a_config_error"},
    {"target": "wirelog", "what": "can.log not UTF-8: UnicodeDecodeError out of iter_can_log "
     "-> WireLogError",
     "fix": "archytas/wirelog.py",
     "test": "test_can_log_not_utf8_is_a_wire_log_error"},
    {"target": "wirelog", "what": "can.log line python-can cannot read: bare ValueError "
     "(7 distinct sites in CanutilsLogReader) -> WireLogError naming the line",
     "fix": "archytas/wirelog.py",
     "test": "test_can_log_line_python_can_cannot_read_is_a_wire_log_error"},
    {"target": "almanac", "what": "RINEX 3 epoch line with five fields: IndexError out of "
     "load_rinex_nav -> RinexError (a ValueError) naming the line",
     "fix": "archytas/gnss/constellation.py",
     "test": "test_rinex3_short_epoch_line_is_a_rinex_error"},
]
