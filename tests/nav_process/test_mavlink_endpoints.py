"""MAVLink endpoint strings and peers (``nav_computer.mavlink.endpoints``).
References: pymavlink's connection strings (``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``udp:``
= ``udpin``); loopback = 127.0.0.0/8 (RFC 1122, Python's ``ipaddress``); the scenario default
``[nav] mavlink_out`` (``archytas.scenario``).  No datagram leaves loopback here."""

from __future__ import annotations

import pytest

from nav_computer.mavlink.endpoints import (
    MAX_PEERS,
    PEER_TIMEOUT_S,
    UdpEndpoint,
    parse_endpoint,
    resolve_endpoints,
)
from tests.helpers.gcs_client import free_udp_port


def test_endpoint_strings_parsed_and_off_loopback_refused_unless_named():
    ep = parse_endpoint("udpout:127.0.0.1:14550")
    assert (ep.kind, ep.host, ep.port) == ("udpout", "127.0.0.1", 14550)
    assert parse_endpoint("udp:127.0.0.2:14540").kind == "udpin"
    assert parse_endpoint("udpin:localhost:14540").host == "127.0.0.1"
    assert parse_endpoint("tcpin:127.0.0.1:5760").kind == "tcpin"
    # a prefix that only looks like loopback is not loopback: parsed, not compared as text
    with pytest.raises(ValueError, match="not an IPv4 address"):
        parse_endpoint("udpout:127.0.0.1.nip.io:14550")
    for bad in ("tcp:127.0.0.1:5760", "udpout:127.0.0.1", "udpout:127.0.0.1:0",
                "udpout:127.0.0.1:70000", "udpout::14550"):
        with pytest.raises(ValueError):
            parse_endpoint(bad)
    # GIVEN an address off this host: refused by default, accepted when the user names it
    with pytest.raises(ValueError, match="not on loopback"):
        parse_endpoint("udpout:10.1.2.3:14550")
    assert parse_endpoint("udpout:10.1.2.3:14550", allow_remote=True).host == "10.1.2.3"
    with pytest.raises(ValueError):
        parse_endpoint("udpin:0.0.0.0:14540")
    assert parse_endpoint("udpin:0.0.0.0:14540", allow_remote=True).kind == "udpin"


def test_endpoint_list_precedence_cli_env_scenario_then_the_monitor():
    sc = ("udpout:127.0.0.1:14550", "udpin:127.0.0.1:14540")
    env = {"ARCHYTAS_MAVLINK_PORT": "14601"}

    def texts(*a):
        return [e.text for e in resolve_endpoints(*a)]

    # the scenario's list, plus the bench monitor's port
    assert texts(sc, env) == [*sc, "udpout:127.0.0.1:14601"]
    # the monitor is not added twice when the scenario already names it
    assert texts(sc, {"ARCHYTAS_MAVLINK_PORT": "14550"}) == list(sc)
    # the environment overrides the scenario; "none" leaves only the monitor
    assert texts(sc, {**env, "ARCHYTAS_MAVLINK_OUT": "udpin:127.0.0.1:14555"}) == [
        "udpin:127.0.0.1:14555", "udpout:127.0.0.1:14601"]
    assert texts(sc, {**env, "ARCHYTAS_MAVLINK_OUT": "none"}) == ["udpout:127.0.0.1:14601"]
    # the command line overrides both; a named remote endpoint is allowed
    assert texts(sc, {**env, "ARCHYTAS_MAVLINK_OUT": "none"}, ["udpout:192.0.2.7:14550"]) == [
        "udpout:192.0.2.7:14550", "udpout:127.0.0.1:14601"]
    # a bad entry is refused with its text
    with pytest.raises(ValueError, match="udpout:nowhere:1"):
        resolve_endpoints(("udpout:nowhere:1",), {})


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_udpin_peers_expire_and_unsigned_senders_never_displace_a_signed_peer():
    clock = _Clock()
    ep = UdpEndpoint(f"udpin:127.0.0.1:{free_udp_port()}", clock=clock)
    try:
        # GIVEN a signed GCS peer
        ep.heard(("127.0.0.1", 40000), signed=True)
        # WHEN more unsigned senders than the table holds speak
        for k in range(3 * MAX_PEERS):
            ep.heard(("127.0.0.1", 41000 + k), signed=False)
        # THEN the table stays bounded and the signed peer is still served
        live = ep.live_peers()
        assert len(live) == MAX_PEERS and ("127.0.0.1", 40000) in live
        # AND a peer silent for longer than the timeout stops receiving
        clock.t += PEER_TIMEOUT_S + 1.0
        ep.heard(("127.0.0.1", 40001), signed=False)
        assert ep.live_peers() == [("127.0.0.1", 40001)]
        # AND with no one heard, nothing is sent (counted)
        clock.t += PEER_TIMEOUT_S + 1.0
        ep.send(b"x")
        assert ep.unsent == 1 and ep.sent == 0
    finally:
        ep.close()


def test_a_table_of_signed_peers_refuses_an_unsigned_newcomer():
    clock = _Clock()
    ep = UdpEndpoint(f"udpin:127.0.0.1:{free_udp_port()}", clock=clock)
    try:
        for k in range(MAX_PEERS):
            ep.heard(("127.0.0.1", 42000 + k), signed=True)
        ep.heard(("127.0.0.1", 43000), signed=False)
        assert ("127.0.0.1", 43000) not in ep.live_peers() and ep.peers_dropped == 1
        assert ep.report()["peers_signed"] == MAX_PEERS
    finally:
        ep.close()
