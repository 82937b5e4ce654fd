"""The GNSS bridge (emulators/gnss_bridge/server.py) read by independent consumers installed from
Debian: RTKLIB's str2str (NTRIP v1 client and TCP client), curl (NTRIP v2: HTTP/1.1 chunked),
gpsd 3.22 with gpspipe (UBX over TCP and over the pty).  Each test skips, naming the package,
when its tool is missing.

The frames are the emulators' own (``tests.helpers.gnss_frames``: RoverEmulator and
StationEmulator on a fake truth, the approach scenario's site and date, straight and level east
at 50 m/s, 300 m above the ellipsoid at the origin).  References: the bytes handed to the bridge
(what the recorder writes to base.rtcm3 / rover.ubx) for the byte-identity checks; the fake truth
for gpsd's fix, within 15 m horizontally and 25 m vertically (the modern profile's standalone
errors are a few metres; GPS SPS 95 % bounds are 9 m / 15 m); gpsd's own built-in geoid table
(a coarse model independent of ours) within 2 m of our EGM96 undulation."""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from archytas.contracts import ubx
from archytas.frames import ecef_to_geodetic, enu_to_ecef
from emulators.gnss_bridge.server import BridgeConfig, GnssBridge
from tests.helpers.gnss_frames import rover_frames, scenario, station_frames

pytestmark = pytest.mark.integration


def need(tool: str, package: str) -> str:
    path = shutil.which(tool) or shutil.which(tool, path="/usr/sbin:/sbin")
    if path is None:
        pytest.skip(f"{tool} not installed (Debian: apt-get install {package})")
    return path


@pytest.fixture(scope="module")
def frames():
    return {"rtcm": station_frames(12.0, "approach"), "ubx": rover_frames(12.0, "approach")}


@pytest.fixture
def bridge(tmp_path):
    b = GnssBridge(BridgeConfig(ubx_tcp_port=0, rtcm_tcp_port=0, ntrip_port=0,
                                pty_link=str(tmp_path / "ttyGNSS0")))
    addr = b.start()
    yield b, addr
    b.stop()


def hostport(a: str) -> tuple[str, int]:
    host, _, port = a.split("/")[0].rpartition(":")
    return host, int(port)


def wait_for(pred, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return False


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> tuple[bytes, bytes]:
    proc.terminate()
    try:
        return proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def publish(b: GnssBridge, wire: str, items: list[bytes], epoch_pause_s: float = 0.0) -> None:
    for f in items:
        (b.publish_ubx if wire == "ubx" else b.publish_rtcm)(f)
        if epoch_pause_s and (wire == "rtcm" or ubx.message_name(f) == "NAV-PVT"):
            time.sleep(epoch_pause_s)


def rtcm_ids(data: bytes) -> list[int]:
    from pyrtcm import RTCMReader

    out = []
    for _raw, parsed in RTCMReader(_Bytes(data), quitonerror=2):
        if parsed is not None:
            out.append(int(parsed.identity))
    return out


class _Bytes:
    """A minimal stream over bytes for pyrtcm's reader."""

    def __init__(self, data: bytes):
        self.data, self.i = data, 0

    def read(self, n: int = 1) -> bytes:
        out = self.data[self.i:self.i + n]
        self.i += len(out)
        return out


# ---------------------------------------------------------------- RTCM 3: str2str and curl


def test_str2str_ntrip_v1_gets_the_rtcm_bytes(bridge, frames, tmp_path):
    str2str = need("str2str", "rtklib")
    b, addr = bridge
    host, port = hostport(addr["ntrip"])
    out = tmp_path / "ntrip.rtcm3"
    # GIVEN RTKLIB's NTRIP client on the mountpoint
    proc = subprocess.Popen([str2str, "-in", f"ntrip://:@{host}:{port}/ARCHYTAS",  # noqa: S603
                             "-out", f"file://{out}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert wait_for(lambda: b.consumers()["rtcm"] == 1), "str2str never connected"
        # WHEN the station's frames cross the bridge
        publish(b, "rtcm", frames["rtcm"])
        want = b"".join(frames["rtcm"])
        assert wait_for(lambda: out.exists() and out.stat().st_size >= len(want) + 2)
    finally:
        stop(proc)
    data = out.read_bytes()
    # THEN the file is the stream byte for byte (after the 2 bytes RTKLIB keeps of the v1 head:
    # it strips "ICY 200 OK\r\n", the blank line that ends the head stays)
    assert data == b"\r\n" + want
    ids = rtcm_ids(data[2:])
    assert len(ids) == len(frames["rtcm"]) and {1004, 1005, 1019} <= set(ids)


def test_str2str_tcp_client_gets_the_rtcm_bytes(bridge, frames, tmp_path):
    str2str = need("str2str", "rtklib")
    b, addr = bridge
    host, port = hostport(addr["rtcm_tcp"])
    out = tmp_path / "tcp.rtcm3"
    proc = subprocess.Popen([str2str, "-in", f"tcpcli://{host}:{port}",  # noqa: S603
                             "-out", f"file://{out}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert wait_for(lambda: b.consumers()["rtcm"] == 1)
        publish(b, "rtcm", frames["rtcm"])
        want = b"".join(frames["rtcm"])
        assert wait_for(lambda: out.exists() and out.stat().st_size >= len(want))
    finally:
        stop(proc)
    assert out.read_bytes() == want


def test_curl_ntrip_v2_chunked_and_sourcetable(bridge, frames, tmp_path):
    curl = need("curl", "curl")
    b, addr = bridge
    host, port = hostport(addr["ntrip"])
    st = subprocess.run([curl, "-s", "--max-time", "5", "-H", "Ntrip-Version: Ntrip/2.0",  # noqa: S603
                         "-D", "-", f"http://{host}:{port}/"], capture_output=True, check=True)
    assert b"Content-Type: gnss/sourcetable" in st.stdout and b"STR;ARCHYTAS;" in st.stdout
    out = tmp_path / "v2.rtcm3"
    proc = subprocess.Popen([curl, "-s", "-N", "-H", "Ntrip-Version: Ntrip/2.0",  # noqa: S603
                             "-o", str(out), f"http://{host}:{port}/ARCHYTAS"])
    try:
        assert wait_for(lambda: b.consumers()["rtcm"] == 1)
        publish(b, "rtcm", frames["rtcm"])
        want = b"".join(frames["rtcm"])
        assert wait_for(lambda: out.exists() and out.stat().st_size >= len(want))
    finally:
        stop(proc)
    # curl undoes the chunked transfer coding: what remains is the stream itself
    assert out.read_bytes() == want


# ---------------------------------------------------------------- UBX: gpsd


def truth_lla(t_s: float) -> tuple[float, float, float]:
    sc = scenario("approach")
    lat, lon = math.radians(sc.origin.lat_deg), math.radians(sc.origin.lon_deg)
    la, lo, h = ecef_to_geodetic(enu_to_ecef(np.array([50.0 * t_s, 0.0, 300.0]), lat, lon, 0.0))
    return math.degrees(la), math.degrees(lo), float(h)


def gpsd_fixes(source: str, b: GnssBridge, frames) -> tuple[list[dict], list[dict]]:
    """gpsd's TPV reports and every DEVICE record it sent (alone or in DEVICES)."""
    gpsd = need("gpsd", "gpsd")
    gpspipe = need("gpspipe", "gpsd-clients")
    port = free_port()
    d = subprocess.Popen([gpsd, "-N", "-n", "-S", str(port), source],  # noqa: S603
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        wait_for(lambda: _listening(port), 10)
        pipe = subprocess.Popen([gpspipe, "-w", f"127.0.0.1:{port}"],  # noqa: S603
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        lines: list[bytes] = []
        reader = threading.Thread(target=lambda: lines.extend(pipe.stdout), daemon=True)
        reader.start()
        try:
            time.sleep(0.5)
            publish(b, "ubx", frames, epoch_pause_s=0.25)
            time.sleep(1.0)
        finally:
            stop(pipe)
            reader.join(5)
        # a new client is told the device as gpsd identified it (DEVICES, after VERSION)
        again = subprocess.run([gpspipe, "-w", "-n", "3", f"127.0.0.1:{port}"],  # noqa: S603
                               capture_output=True, timeout=20)
        lines += again.stdout.splitlines()
    finally:
        stop(d)
    msgs = [json.loads(x) for x in lines if x.startswith(b"{")]
    devices = [m for m in msgs if m.get("class") == "DEVICE"]
    devices += [d for m in msgs if m.get("class") == "DEVICES" for d in m.get("devices", [])]
    return [m for m in msgs if m.get("class") == "TPV"], devices


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def check_fixes(tpvs: list[dict], devices: list[dict]) -> None:
    from archytas.geoid import load_default

    fixes = [m for m in tpvs if m.get("mode") == 3]
    assert len(fixes) >= 5, tpvs[:3]
    sc = scenario("approach")
    t0 = sc.time.start_utc.timestamp()
    n_geoid = load_default().undulation_m(sc.origin.lat_deg, sc.origin.lon_deg)
    for m in fixes:
        from datetime import datetime

        t = datetime.fromisoformat(m["time"].replace("Z", "+00:00")).timestamp() - t0
        lat, lon, h = truth_lla(t)
        north = (m["lat"] - lat) * 111_000.0
        east = (m["lon"] - lon) * 111_000.0 * math.cos(math.radians(lat))
        assert math.hypot(north, east) < 15.0, (t, north, east)
        assert abs(m["altHAE"] - h) < 25.0, (t, m["altHAE"], h)
        # MSL is ours (EGM96), and gpsd's own coarse geoid table agrees within 2 m
        assert m["altHAE"] - m["altMSL"] == pytest.approx(n_geoid, abs=0.05)
        assert m["geoidSep"] == pytest.approx(n_geoid, abs=2.0)
    # gpsd identified the receiver from our MON-VER answer
    assert any(d.get("driver") == "u-blox" and "PROTVER=18.00" in d.get("subtype1", "")
               for d in devices), devices


def test_gpsd_over_tcp_reports_a_3d_fix_near_truth(bridge, frames):
    b, addr = bridge
    tpvs, devices = gpsd_fixes(f"tcp://{addr['ubx_tcp']}", b, frames["ubx"])
    check_fixes(tpvs, devices)
    cmds = b.report()["commands"]
    # gpsd configured the port: its CFG-MSG sets were acknowledged
    assert cmds.get("ACK CFG-MSG (set)", 0) > 0 and cmds.get("MON-VER poll", 0) > 0


def test_gpsd_over_the_pty_reports_a_3d_fix(bridge, frames):
    b, addr = bridge
    link = Path(addr["ubx_pty"])
    assert link.is_symlink() and link.resolve() == Path(addr["ubx_pty_device"])
    tpvs, devices = gpsd_fixes(str(link), b, frames["ubx"])
    check_fixes(tpvs, devices)


# ---------------------------------------------------------------- delivery rules, bad input


def test_tcp_ubx_whole_frames_answers_and_a_slow_consumer(tmp_path, frames):
    from pyubx2 import POLL, UBXMessage

    b = GnssBridge(BridgeConfig(ubx_tcp_port=0, rtcm_tcp_port=None, ntrip_port=None,
                                max_buffer_bytes=65536))
    addr = b.start()
    try:
        host, port = hostport(addr["ubx_tcp"])
        slow = socket.socket()  # never reads; a small receive window (set before connect)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.connect((host, port))
        fast = socket.create_connection((host, port))
        assert wait_for(lambda: b.consumers()["ubx"] == 2)
        fast.sendall(UBXMessage("MON", "MON-VER", POLL).serialize())
        got = bytearray()
        fast.settimeout(5)
        while b"\xb5\x62\x0a\x04" not in got:
            got += fast.recv(65536)
        many = frames["ubx"] * 200  # ~ 4 MB: more than loopback socket buffers hold
        sender = threading.Thread(target=publish, args=(b, "ubx", many), daemon=True)
        sender.start()
        sender.join(30)
        fast.settimeout(1.0)
        with pytest.raises(TimeoutError):
            while True:
                chunk = fast.recv(65536)
                if not chunk:
                    break
                got += chunk
        rep = b.report()["dropped_frames"]
        # THEN the reading consumer got the MON-VER answer, then whole frames in order: the
        # published sequence less exactly the frames its own counter says were dropped
        bounds = list(_frame_bounds(bytes(got)))
        assert bounds[-1][1] == len(got)  # nothing cut
        recv = [bytes(got[i:j]) for i, j in bounds]
        assert ubx.message_name(recv[0]) == "MON-VER"
        k = 0
        for f in recv[1:]:
            while many[k] != f:
                k += 1
            k += 1
        dropped_fast = rep.get(f"ubx_tcp {_name(fast)}", 0)
        assert len(recv) - 1 + dropped_fast == len(many)
        # AND the slow one lost whole frames too (counted); the bridge goes on
        assert rep.get(f"ubx_tcp {_name(slow)}", 0) > 0
        slow.close()
        fast.close()
    finally:
        b.stop()


def _name(s: socket.socket) -> str:
    h, p = s.getsockname()[:2]
    return f"{h}:{p}"


def _frame_bounds(data: bytes):
    i = 0
    while i + 8 <= len(data):
        n = int.from_bytes(data[i + 4:i + 6], "little")
        yield i, i + 8 + n
        i += 8 + n


def test_garbage_from_consumers_never_stops_the_bridge(bridge, frames):
    b, addr = bridge
    rng = np.random.default_rng(15)
    for key in ("ubx_tcp", "rtcm_tcp", "ntrip"):
        host, port = hostport(addr[key])
        for _ in range(5):
            with socket.create_connection((host, port)) as s:
                s.sendall(rng.integers(0, 256, 2048, dtype=np.uint8).tobytes())
                time.sleep(0.02)
    with socket.create_connection(hostport(addr["ntrip"])) as s:  # a head never finished
        s.sendall(b"GET /ARCHYTAS HTTP/1.0\r\n")
    # the bridge still serves: a fresh NTRIP v1 client gets the sourcetable
    with socket.create_connection(hostport(addr["ntrip"])) as s:
        s.sendall(b"GET / HTTP/1.0\r\n\r\n")
        s.settimeout(5)
        resp = b""
        while b"ENDSOURCETABLE" not in resp:
            chunk = s.recv(4096)
            if not chunk:
                break
            resp += chunk
    assert resp.startswith(b"SOURCETABLE 200 OK") and b"ENDSOURCETABLE" in resp
    with socket.create_connection(hostport(addr["ntrip"])) as s:
        s.sendall(b"BREW /ARCHYTAS HTCPCP/1.0\r\n\r\n")
        s.settimeout(5)
        assert s.recv(4096).startswith(b"HTTP/1.0 400 Bad Request")
    reqs = b.report()["ntrip_requests"]
    assert reqs.get("incomplete", 0) + reqs.get("400 Bad Request", 0) >= 6, reqs


def test_pty_is_a_serial_line_answers_and_no_stale_frames(bridge, frames):
    import os
    import termios

    from pyubx2 import POLL, UBXMessage

    b, addr = bridge
    link = addr["ubx_pty"]
    # GIVEN nobody has the port open: frames are not kept for a later consumer
    publish(b, "ubx", frames["ubx"][:20])
    assert wait_for(lambda: b.report()["pty_frames_unheard"] == 20, 5)
    fd = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        # THEN an opener finds the line raw (no echo, no CR/LF mapping) at the configured baud
        attrs = termios.tcgetattr(fd)
        assert not attrs[3] & (termios.ICANON | termios.ECHO) and attrs[4] == termios.B115200
        time.sleep(0.3)  # the bridge notices the opener within its 0.2 s check
        with pytest.raises(BlockingIOError):
            os.read(fd, 65536)  # nothing stale
        # WHEN frames cross while it is open, and it polls MON-VER
        os.write(fd, UBXMessage("MON", "MON-VER", POLL).serialize())
        time.sleep(0.3)
        publish(b, "ubx", frames["ubx"][20:40])
        want = b"".join(frames["ubx"][20:40])
        got = b""
        deadline = time.monotonic() + 5
        while len(got) < len(want) + 168 and time.monotonic() < deadline:
            try:
                got += os.read(fd, 65536)
            except BlockingIOError:
                time.sleep(0.02)
        # THEN it reads the MON-VER answer and the frames, unchanged
        assert got[:4] == b"\xb5\x62\x0a\x04" and got[168:] == want
    finally:
        os.close(fd)
