"""The lockstep gate takes an ack's node from its key expression (archytas/clock/ack/<node>,
the key the router's ACL lets only that node publish on), never from the payload: a node logged
in as itself cannot ack for another.  No bus: the gate's subscriber callback is driven with
samples as Zenoh would deliver them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from archytas.clock import LockstepGate
from archytas.contracts import keys
from archytas.contracts.clock import Ack


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    key_expr: str
    payload: _Payload


class _Session:
    def __init__(self) -> None:
        self.callback = None

    def declare_subscriber(self, key, callback):
        self.callback = callback
        return self

    def undeclare(self) -> None:
        pass


def _gate():
    s = _Session()
    return LockstepGate(s, ["nav_computer", "recorder"]), s.callback


def test_an_ack_naming_another_node_is_refused():
    gate, deliver = _gate()
    # GIVEN the recorder, on its own key, claiming to be the nav computer at t = 100 s
    deliver(_Sample(keys.ack_key("recorder"), _Payload(Ack("nav_computer", 100.0).encode())))
    # THEN the nav computer has not acked, and the impersonation is counted
    assert gate.missing() == ["nav_computer", "recorder"]
    assert gate.refused == {"impersonation": 1}
    with pytest.raises(TimeoutError):
        gate.wait_until(50.0, stall_timeout_s=0.05)


def test_acks_count_for_the_node_of_their_key():
    gate, deliver = _gate()
    deliver(_Sample(keys.ack_key("nav_computer"), _Payload(Ack("nav_computer", 10.0).encode())))
    deliver(_Sample(keys.ack_key("recorder"), _Payload(Ack("recorder", 10.0).encode())))
    gate.wait_until(10.4, stall_timeout_s=0.5)  # both at 10 s: t <= 10 + window released
    assert gate.slowest() == pytest.approx(10.0) and gate.refused == {}


@pytest.mark.parametrize(("key", "payload", "reason"), [
    (keys.ack_key("nav_computer"), b"{not json", "undecodable"),
    (keys.ack_key("nav_computer"), Ack("nav_computer", math.nan).encode(), "not_finite"),
    (keys.ack_key("nav_computer"), Ack("nav_computer", math.inf).encode(), "not_finite"),
    (f"{keys.CLOCK_ACK}/nav_computer/x", Ack("nav_computer", 1.0).encode(), "bad_key"),
])
def test_bad_acks_are_refused_by_reason(key, payload, reason):
    gate, deliver = _gate()
    deliver(_Sample(key, _Payload(payload)))
    assert gate.refused == {reason: 1} and "nav_computer" in gate.missing()


def test_ack_node_reads_only_a_single_node_segment():
    assert keys.ack_node("archytas/clock/ack/imu_can") == "imu_can"
    for bad in ("archytas/clock/ack/", "archytas/clock/ack/a/b", "archytas/clock/ack/*",
                "archytas/clock/done", "other/clock/ack/imu_can"):
        assert keys.ack_node(bad) is None, bad
