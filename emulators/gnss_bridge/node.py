"""GNSS bridge node: Zenoh (``keys.ROVER_UBX``, ``keys.BASE_RTCM3``) -> ``GnssBridge``.

Not a lockstep node: it only listens, so it never holds the bench's clock.  It ends when the
flight node has said Done and no frame has arrived for ``QUIET_S`` (the receivers finish their
last epochs after Done), or on SIGTERM/SIGINT.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

from archytas.contracts import keys
from emulators.gnss_bridge.server import BridgeConfig, GnssBridge

QUIET_S = 1.0
MAX_AFTER_DONE_S = 10.0


def config_from_scenario(sc, run_dir: Path) -> BridgeConfig:
    b = sc.gnss_bridge

    def port(v: int) -> int | None:
        return None if v < 0 else v

    link = None
    if b.pty_link:
        p = Path(b.pty_link)
        link = str(p if p.is_absolute() else run_dir / p)
    return BridgeConfig(
        listen_host=b.listen_host, ubx_tcp_port=port(b.ubx_tcp_port),
        rtcm_tcp_port=port(b.rtcm_tcp_port), ntrip_port=port(b.ntrip_port),
        mountpoint=b.mountpoint, ntrip_user=b.ntrip_user, ntrip_password=b.ntrip_password,
        pty_link=link, baud=b.baud, epoch_interval_ms=int(round(1000.0 / sc.gnss.rate_hz)),
        station_lat_deg=sc.reference_station.lat_deg,
        station_lon_deg=sc.reference_station.lon_deg,
        format_details=_FORMAT_DETAILS[sc.reference_station.observations])


# what the reference station sends, per ``[reference_station] observations`` (its node: 1005
# or 1006 every 10 s, 1019 on a new IODE, 1033 with the MSM sets, observations every epoch)
_FORMAT_DETAILS = {
    "1004": "1004(1),1005(10),1019",
    "msm4": "1074(1),1006(10),1019,1033(10)",
    "msm7": "1077(1),1006(10),1019,1033(10)",
}


def main(ctx) -> int:
    from archytas.bus.zenoh_bus import open_client

    cfg = config_from_scenario(ctx.scenario, ctx.run_dir)
    if cfg.listen_host not in ("127.0.0.1", "::1", "localhost"):
        print(f"gnss_bridge: listening on {cfg.listen_host} (not loopback), as configured",
              flush=True)
    bridge = GnssBridge(cfg)
    try:
        addresses = bridge.start()
    except OSError as exc:
        print(f"gnss_bridge: cannot open its transports on {cfg.listen_host}: {exc}",
              file=sys.stderr, flush=True)
        return 1
    (ctx.run_dir / "gnss_bridge.json").write_text(json.dumps(addresses, indent=2))
    print("gnss_bridge: " + ", ".join(f"{k} {v}" for k, v in addresses.items()), flush=True)

    stop = threading.Event()
    done = threading.Event()
    last = [time.monotonic()]

    def on_ubx(sample) -> None:
        last[0] = time.monotonic()
        bridge.publish_ubx(sample.payload.to_bytes())

    def on_rtcm(sample) -> None:
        last[0] = time.monotonic()
        bridge.publish_rtcm(sample.payload.to_bytes())

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = open_client(ctx.zenoh_endpoint)
    subs = [session.declare_subscriber(keys.ROVER_UBX, on_ubx),
            session.declare_subscriber(keys.BASE_RTCM3, on_rtcm),
            session.declare_subscriber(keys.CLOCK_DONE, lambda _s: done.set())]
    done_at: float | None = None
    try:
        while not stop.wait(0.1):
            if done.is_set():
                now = time.monotonic()
                done_at = done_at or now
                if now - last[0] > QUIET_S or now - done_at > MAX_AFTER_DONE_S:
                    break
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        bridge.stop()
    ctx.write_report(bridge.report())
    print(f"gnss_bridge: {bridge.stats.ubx_in} UBX and {bridge.stats.rtcm_in} RTCM frames "
          "forwarded", flush=True)
    return 0
