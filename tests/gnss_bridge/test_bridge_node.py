"""The bridge as a bench process: ``python -m emulators.gnss_bridge`` behind a Zenoh router with
the bench's access control (its own login, archytas/bus/acl.py), forwarding what the receivers
publish on ``keys.ROVER_UBX`` / ``keys.BASE_RTCM3`` to its TCP consumers byte for byte, writing
the addresses it bound, and ending by itself after the flight node's Done.  Plus the launcher
and scenario wiring (``[gnss_bridge]``, ``archytas up`` enabling it).  Reference: the frames
published (what the recorder would write)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from archytas.bus import acl
from archytas.contracts import keys
from archytas.contracts.clock import Done
from archytas.scenario import (
    ConfigError,
    apply_overrides,
    dump_scenario_toml,
    load_scenario,
    parse_scenario,
)
from tests.helpers.gnss_frames import rover_frames, station_frames

REPO = Path(__file__).resolve().parents[2]


def _free() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


@pytest.mark.integration
def test_node_forwards_zenoh_frames_and_ends_after_done(tmp_path):
    import zenoh

    from archytas.bus.zenoh_bus import client_config, reliable_publisher

    # GIVEN a router with the bench's ACL and the bridge node logged in as gnss_bridge
    run = tmp_path / "run"
    run.mkdir()
    creds = acl.make_credentials()
    acl_path = acl.write_router_acl(run / "zenoh", creds)
    zport = _free()
    ep = f"tcp/127.0.0.1:{zport}"
    sc = load_scenario("approach")
    sc = replace(sc, gnss_bridge=replace(sc.gnss_bridge, enabled=True, ubx_tcp_port=0,
                                         rtcm_tcp_port=0, ntrip_port=0))
    (run / "scenario.toml").write_text(dump_scenario_toml(sc))
    env = dict(os.environ, ARCHYTAS_ZENOH=ep, ARCHYTAS_RUN_DIR=str(run),
               ARCHYTAS_SCENARIO=str(run / "scenario.toml"), PYTHONPATH=str(REPO),
               **acl.node_env("gnss_bridge", creds))
    router = subprocess.Popen([sys.executable, "-m", "archytas.bus.router",  # noqa: S603
                               "--listen", ep, "--acl", str(acl_path)], cwd=REPO)
    node = None
    pubs = []
    try:
        assert _wait(lambda: _listening(zport))
        node = subprocess.Popen([sys.executable, "-m", "emulators.gnss_bridge"],  # noqa: S603
                                cwd=run, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT)
        assert _wait(lambda: (run / "gnss_bridge.json").exists()), "bridge wrote no addresses"
        addr = json.loads((run / "gnss_bridge.json").read_text())
        assert Path(addr["ubx_pty"]) == run / "ttyGNSS0"  # relative pty_link: in the run folder
        host, port = addr["ubx_tcp"].rsplit(":", 1)
        rhost, rport = addr["rtcm_tcp"].rsplit(":", 1)
        ubx_c = socket.create_connection((host, int(port)))
        rtcm_c = socket.create_connection((rhost, int(rport)))
        # the emulators' logins, as on the bench (only they may put their wires)
        rx = zenoh.open(client_config(ep, "gps_receiver", creds["gps_receiver"]))
        st = zenoh.open(client_config(ep, "reference_station", creds["reference_station"]))
        fd = zenoh.open(client_config(ep, "flight_dynamics", creds["flight_dynamics"]))
        pubs = [rx, st, fd]
        pu, pr = reliable_publisher(rx, keys.ROVER_UBX), reliable_publisher(st, keys.BASE_RTCM3)
        assert _wait(lambda: pu.matching_status.matching and pr.matching_status.matching)
        time.sleep(0.3)  # the bridge's TCP accept ran (the connections above were queued)
        ubx_frames, rtcm_frames = rover_frames(3.0, "approach"), station_frames(3.0, "approach")
        # WHEN the receivers publish
        for f in ubx_frames:
            pu.put(f)
        for f in rtcm_frames:
            pr.put(f)
        # THEN the consumers get exactly those bytes
        for sock, frames in ((ubx_c, ubx_frames), (rtcm_c, rtcm_frames)):
            want = b"".join(frames)
            got = b""
            sock.settimeout(10)
            while len(got) < len(want):
                chunk = sock.recv(65536)
                assert chunk, "connection closed early"
                got += chunk
            assert got == want
        # AND after Done the node ends by itself, exit 0, with its report
        reliable_publisher(fd, keys.CLOCK_DONE).put(Done(3.0).encode())
        assert node.wait(15) == 0, node.stdout.read().decode()
        rep = json.loads((run / "reports" / "gnss_bridge.json").read_text())
        assert rep["ubx_frames_in"] == len(ubx_frames)
        assert rep["rtcm_frames_in"] == len(rtcm_frames)
        assert not (run / "ttyGNSS0").exists()  # the pty link is removed with the pty
        ubx_c.close()
        rtcm_c.close()
    finally:
        for s in pubs:
            s.close()
        if node is not None and node.poll() is None:
            node.terminate()
            node.wait(10)
        router.terminate()
        router.wait(10)


def test_scenario_section_validated_and_overridden():
    sc = load_scenario("approach")
    assert sc.gnss_bridge.enabled is False and sc.gnss_bridge.listen_host == "127.0.0.1"
    on = apply_overrides(sc, {"gnss_bridge.enabled": True,
                              "gnss_bridge.listen_host": "192.0.2.10"}, env={})
    assert on.gnss_bridge.enabled and on.gnss_bridge.listen_host == "192.0.2.10"
    env = apply_overrides(sc, None, env={"ARCHYTAS_GNSS_BRIDGE": "yes"})
    assert env.gnss_bridge.enabled
    for bad in ({"gnss_bridge.enabled": "maybe"}, {"gnss_bridge.listen_host": "my-laptop"}):
        with pytest.raises(ConfigError, match="gnss_bridge"):
            apply_overrides(sc, bad, env={})
    raw = tomllib.loads(dump_scenario_toml(on))
    assert parse_scenario(raw).gnss_bridge == on.gnss_bridge  # round trip through the run folder
    for key, value in (("baud", 1234), ("ntrip_port", 70000), ("mountpoint", "a b"),
                       ("ntrip_user", "u"), ("colour", "red")):
        r = dict(raw)
        r["gnss_bridge"] = dict(raw["gnss_bridge"], **{key: value})
        with pytest.raises(ConfigError, match="gnss_bridge"):
            parse_scenario(r)


def test_launcher_starts_the_bridge_only_when_enabled(tmp_path):
    from archytas.app.launcher import Bench

    sc = load_scenario("approach")
    off = Bench(sc, tmp_path / "a", acl=False)
    assert "gnss_bridge" not in [s.name for s in off.specs]
    on = Bench(replace(sc, gnss_bridge=replace(sc.gnss_bridge, enabled=True)), tmp_path / "b",
               acl=False)
    names = [s.name for s in on.specs]
    assert names.index("gnss_bridge") < names.index("flight_dynamics")


def test_up_enables_the_bridge_and_cli_can_turn_it_off(monkeypatch, tmp_path):
    from archytas.app import cli, launcher

    seen = {}

    def fake_prepare(scenario, out_dir, overrides, default_mode=None, force=False):
        seen.update(overrides)
        raise ConfigError("stop here")

    monkeypatch.setattr(launcher, "prepare", fake_prepare)
    monkeypatch.delenv("ARCHYTAS_GNSS_BRIDGE", raising=False)
    assert cli.main(["up", "approach", "--out", str(tmp_path)]) == 2
    assert seen["gnss_bridge.enabled"] is True and seen["gnss_bridge.listen_host"] is None
    assert cli.main(["up", "approach", "--no-gnss-bridge", "--gnss-listen", "::1"]) == 2
    assert seen["gnss_bridge.enabled"] is False and seen["gnss_bridge.listen_host"] == "::1"
