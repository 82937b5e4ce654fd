"""The station's message set: ``[reference_station] observations`` (scenario key, validated) and
``ARCHYTAS_BASE_OBSERVATIONS`` (environment), what each set sends (docs/rtk_wire.md)."""

import math
from dataclasses import replace

import pytest

from archytas.contracts import rtcm3
from archytas.scenario import (
    ConfigError,
    apply_overrides,
    dump_scenario_toml,
    load_scenario,
    parse_scenario,
)
from emulators.reference_station.node import BaseRtcmEncoder, StationEmulator


def test_default_is_1004_and_the_key_is_validated():
    sc = load_scenario("approach")
    assert sc.reference_station.observations == "1004"
    assert apply_overrides(sc, env={"ARCHYTAS_BASE_OBSERVATIONS": "msm7"}) \
        .reference_station.observations == "msm7"
    with pytest.raises(ConfigError, match=r"reference_station.observations = 'msm5' is not "
                                          r"allowed; allowed values: 1004, msm4, msm7"):
        apply_overrides(sc, env={"ARCHYTAS_BASE_OBSERVATIONS": "msm5"})
    import tomllib

    raw = tomllib.loads(dump_scenario_toml(replace(
        sc, reference_station=replace(sc.reference_station, observations="msm4"))))
    assert raw["reference_station"]["observations"] == "msm4"
    assert parse_scenario(raw, "x").reference_station.observations == "msm4"
    raw["reference_station"]["observations"] = 1077
    with pytest.raises(ConfigError, match="reference_station.observations"):
        parse_scenario(raw, "x")


class _Pub:
    def __init__(self):
        self.frames = []

    def put(self, b):
        self.frames.append(b)


@pytest.mark.parametrize("obs, first, epoch_type", [
    ("1004", [1005], 1004), ("msm4", [1006, 1033], 1074), ("msm7", [1006, 1033], 1077)])
def test_message_sets(obs, first, epoch_type):
    sc = load_scenario("approach")
    sc = replace(sc, reference_station=replace(sc.reference_station, observations=obs))
    rx_enc = StationEmulator(sc, _Pub()).enc
    assert rx_enc.observations == obs
    site = sc.reference_station
    ep = rx_enc.rx.epoch(sc.time.start_gps.seconds, rx_enc.arp_ecef_m, (0, 0, 0),
                         math.radians(site.lat_deg), math.radians(site.lon_deg), site.alt_m)
    types = [rtcm3.message_type(f) for f in rx_enc.frames(ep)]
    assert types[:len(first)] == first and types[-1] == epoch_type
    assert set(types[len(first):-1]) == {1019}
    dec = rtcm3.RtcmDecoder()
    msgs = [dec.feed(f) for f in rx_enc.frames(ep)]
    assert dec.rejected == {} and all(m is not None for m in msgs)
    with pytest.raises(ValueError, match="allowed: 1004, msm4, msm7"):
        BaseRtcmEncoder(rx_enc.rx, site, observations="1075")
