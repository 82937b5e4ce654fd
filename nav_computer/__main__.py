"""``python -m nav_computer [--estimator E] [--mavlink ENDPOINT ...]`` plus the common node flags
(``archytas.node``): the live navigation computer (``nav_computer.live.main``)."""

from archytas.node import run_node
from nav_computer.live import main


def _extra(p) -> None:
    p.add_argument("--mavlink", action="append", default=None, metavar="ENDPOINT",
                   help="MAVLink endpoint, pymavlink style (repeatable); default "
                        "udpout:127.0.0.1:$ARCHYTAS_MAVLINK_PORT (14550)")


if __name__ == "__main__":
    run_node("nav_computer", main, "navigation computer: wires in, MAVLink out", extra_args=_extra)
