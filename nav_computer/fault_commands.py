"""MAV_CMD_INJECT_FAILURE from a ground station, bridged to the bench's fault layer.

COMMAND_LONG / COMMAND_INT arrive already authenticated (``MavlinkOut``); only
MAV_CMD_INJECT_FAILURE is handled: mapped by ``contracts.faults.mavlink_to_command`` and, if
ACCEPTED, forwarded as a fault command (``keys.FAULT_CMD``, through ``sink``).  The navigation
computer itself never applies a fault: it only passes the ground station's request on, as a
test harness on a real aircraft's bus would.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from nav_computer.modes import SEVERITY_WARNING, EventLog


class FaultCommandBridge:
    def __init__(self, sink: Callable[[bytes], None] | None, log: EventLog) -> None:
        self.sink = sink  # a fault command for keys.FAULT_CMD (None: no fault link)
        self.log = log
        self.counts: Counter[str] = Counter()

    def on_command(self, m, now_gps_s: float) -> int:
        """The MAV_RESULT for one command at bench time ``now_gps_s``."""
        from pymavlink.dialects.v20 import common as mav2

        from archytas.contracts.faults import encode_command, mavlink_to_command

        if m.command != mav2.MAV_CMD_INJECT_FAILURE:
            self.counts["unsupported_command"] += 1
            return mav2.MAV_RESULT_UNSUPPORTED
        now = round(now_gps_s - self.log.start_gps_s, 6)
        req = mavlink_to_command(m.param1, m.param2, m.param3, start_s=now)
        self.counts[f"result_{req.result}"] += 1
        if req.result == mav2.MAV_RESULT_ACCEPTED and req.command is not None:
            if self.sink is None:
                self.counts["no_fault_link"] += 1
                return mav2.MAV_RESULT_TEMPORARILY_REJECTED
            self.sink(encode_command(req.command))
            self.log.emit(now_gps_s, "fault_injected", f"fault injected: {req.reason}"[:50],
                          SEVERITY_WARNING)
        return req.result
