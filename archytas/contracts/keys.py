"""Zenoh key expressions: the one table of every key on the bench (docs/architecture.md repeats it).

| key | publisher | payload |
| --- | --- | --- |
| archytas/truth | flight_dynamics | contracts.truth TruthState v1 (binary), 200 Hz |
| archytas/gnss/rover/ubx | gps_receiver | one UBX frame per sample (RXM-RAWX, NAV-PVT, ...) |
| archytas/gnss/base/rtcm3 | reference_station | one RTCM 3 frame per sample (1005/1019/1004/MSM) |
| archytas/clock/ack/<node> | every lockstep node | contracts.clock Ack (JSON): sim time processed |
| archytas/clock/done | flight_dynamics | contracts.clock Done (JSON): end of scenario, sim time |
| archytas/fault/cmd | fault injector, nav computer (INJECT_FAILURE) | contracts.faults command |
| archytas/fault/state/<target> | each emulator | the faults it has active (JSON) |
| archytas/log/<node> | every node | STATUSTEXT-like events (JSON), for the ground station |
"""

PREFIX = "archytas"
TRUTH = f"{PREFIX}/truth"
ROVER_UBX = f"{PREFIX}/gnss/rover/ubx"
BASE_RTCM3 = f"{PREFIX}/gnss/base/rtcm3"
CLOCK_ACK = f"{PREFIX}/clock/ack"  # + "/<node>"
CLOCK_ACK_ALL = f"{PREFIX}/clock/ack/*"
CLOCK_DONE = f"{PREFIX}/clock/done"
FAULT_CMD = f"{PREFIX}/fault/cmd"
FAULT_STATE = f"{PREFIX}/fault/state"  # + "/<target>"
LOG = f"{PREFIX}/log"  # + "/<node>"


def ack_key(node: str) -> str:
    return f"{CLOCK_ACK}/{node}"


def ack_node(key_expr: str) -> str | None:
    """The node an ack is from, read from its key (``archytas/clock/ack/<node>``: the key the
    router's access control lets only that node publish on), never from the payload; None for a
    key that is not one node's ack key."""
    prefix = CLOCK_ACK + "/"
    if not key_expr.startswith(prefix):
        return None
    node = key_expr[len(prefix):]
    return node if node and "/" not in node and "*" not in node and "$" not in node else None
