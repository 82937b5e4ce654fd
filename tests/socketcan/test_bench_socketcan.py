"""The whole bench on real SocketCAN (vcan0) against the loopback transport, in fast mode.

GIVEN the half-doublet shortened to DURATION_S of flight (no replay variants, no evaluation: only
the live wires and the nav computer's output are compared), seed SEED,
WHEN it runs once on the loopback transport and once with ``CAN_INTERFACE=socketcan
CAN_CHANNEL=vcan0`` while ``candump -L vcan0`` records the live bus,
THEN nothing is lost (IMU frames sent = recorder logged = nav computer received, no kernel drop in
any node), truth, every wire and the nav output are byte-identical between the transports,
candump's frames are can.log's frame for frame and ``cantools decode`` reads them with the DBC;
and WHEN vcan0 goes down mid-run for OUTAGE_SIM_S (0.6 s) of the bench's simulated clock (taken down
at 1 s of sim, brought up when the IMU's lockstep ack has advanced 0.6 s past the last sample that
went through: independent of the host's speed), THEN the nav computer flags "IMU lost" once,
within 1 s of the last sample, keeps running (one counted receive error per socket, no busy loop)
and says "IMU regained" at the first sample after the link is back.

The loopback half runs here unless ``ARCHYTAS_SOCKETCAN_REFERENCE`` names a loopback run folder of
the same scenario, seed and duration made elsewhere (tests/socketcan/test_vcan_uml.py makes it on
the host, where it is faster, and hands it to the guest).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from archytas.app.launcher import REPO_ROOT, run
from archytas.bus.can_bus import SampleClock, open_can_bus, rcvbuf_bytes_for
from tests.helpers.vcan import CHANNEL

pytestmark = [pytest.mark.socketcan, pytest.mark.integration, pytest.mark.bench]
SEED = 11
DURATION_S = 3.0
REFERENCE_ENV = "ARCHYTAS_SOCKETCAN_REFERENCE"
WIRES = ("truth.csv", "truth.bin", "rover.ubx", "base.rtcm3", "can.log")
FIRST_FRAME_WAIT_S = 300.0  # the bench's start in the one-CPU guest (every node imports at once)
CANDUMP = shutil.which("candump") or "/usr/bin/candump"
STDBUF = shutil.which("stdbuf") or "/usr/bin/stdbuf"
IMU_LOST_AFTER_S = 0.2  # the nav computer's watchdog (nav_computer.node.IMU_LOST_AFTER_S)
# the flag is raised on the IMU's acknowledged clock (0.02 s steps) against the clock at which the
# last sample arrived, which may lead that sample's time by the acks already seen: slack 0.1 s
WATCHDOG_SLACK_S = 0.1
# the link-flap outage, on the bench clock (_LinkFlapper): 0.6 s of sim, three watchdog times, from
# 1 s of sim on; its reaction (the bench time between the IMU's ack that ends the outage and the
# IMU's first frame through) is bounded by REACTION_MAX_S: measured in docs/socketcan.md
OUTAGE_SIM_S = 0.6
REACTION_MAX_S = 0.5
FLAP_RUN_S = 7.0
# every node but the ground station (MAVLink monitor and dashboard: not compared here); in the
# one-CPU guest each process less shortens the start, when every node imports at once
NODES = ["recorder", "imu_can", "gps_receiver", "reference_station", "nav_computer"]
_BUS_LINE = re.compile(r"can bus (\S+): received (\d+), sent (\d+), kernel drops (\d+), "
                       r"receive buffer (\d+) B, errors (.*)$")


def scenario_file(tmp: Path) -> Path:
    """half-doublet without its replay variants (the live nav computer's output is compared)."""
    text = (REPO_ROOT / "scenarios" / "half-doublet.toml").read_text()
    text, n = re.subn(r"(?m)^replays\s*=.*$", "replays = []", text)
    assert n == 1, "scenarios/half-doublet.toml has no nav.replays line to replace"
    path = tmp / "half-doublet-socketcan.toml"
    path.write_text(text)
    return path


def run_bench(scenario: Path, out: Path, interface: str, duration_s: float = DURATION_S,
              zenoh_port: int | None = None) -> dict:
    env = {"CAN_INTERFACE": interface}
    if interface == "socketcan":
        env["CAN_CHANNEL"] = CHANNEL
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        if interface != "socketcan":
            mp.delenv("CAN_CHANNEL", raising=False)
        return run(str(scenario), out, {"duration_s": duration_s, "seed": SEED}, progress=False,
                   evaluate=False, nodes=NODES, zenoh_port=zenoh_port)


def bus_lines(run_dir: Path, node: str) -> list[dict]:
    """The SocketCAN bus's closing line(s) in a node's log (archytas.bus.can_bus)."""
    out = []
    for line in (run_dir / "logs" / f"{node}.log").read_text().splitlines():
        m = _BUS_LINE.search(line)
        if m:
            out.append({"received": int(m[2]), "sent": int(m[3]), "kernel_drops": int(m[4]),
                        "rcvbuf_bytes": int(m[5]), "errors": m[6]})
    return out


def frames_of(path: Path) -> list[str]:
    """``ID#DATA`` of each candump -L line (timestamps and interface names differ by design)."""
    return [line.split()[1 if line.count(" ") == 1 else 2]
            for line in path.read_text().splitlines() if line.startswith("(")]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("socketcan")
    sc = scenario_file(tmp)
    ref = os.environ.get(REFERENCE_ENV)
    t0 = time.monotonic()
    if ref:
        loop_dir = Path(ref)
    else:
        loop_dir = tmp / "loopback"
        run_bench(sc, loop_dir, "archytas_loopback")
    t_loop = time.monotonic() - t0
    dump = tmp / "candump.log"
    # candump with the bench's receive queue (-r: the one-CPU guest may leave it behind by
    # seconds under load; the default 212 KB holds 278 frames) and line-buffered output, so that
    # at the end it is stopped only once it has written every frame can.log holds: SIGTERM ends
    # candump with what its socket still queues unread (measured: the comparison failed on a
    # host at load 11 with a fixed 0.5 s wait)
    with dump.open("w") as f:
        cd = subprocess.Popen([STDBUF, "-oL", CANDUMP, "-L", "-r", str(rcvbuf_bytes_for()),
                               CHANNEL], stdout=f)
    time.sleep(0.5)  # candump bound before the first frame (the bench takes > 30 s to start)
    try:
        rep = run_bench(sc, tmp / "socketcan", "socketcan")
    finally:
        want = len(frames_of(tmp / "socketcan" / "can.log")) if (
            tmp / "socketcan" / "can.log").exists() else 0
        deadline = time.monotonic() + 120.0
        while len(frames_of(dump)) < want and time.monotonic() < deadline:
            time.sleep(0.5)
        cd.terminate()
        cd.wait(10)
    t_sock = time.monotonic() - t0 - t_loop
    print(f"\nloopback run {t_loop:.1f} s wall{' (given)' if ref else ''}, socketcan run "
          f"{t_sock:.1f} s wall", file=sys.stderr)
    return loop_dir, tmp / "socketcan", rep, dump


def test_nothing_lost_on_socketcan(runs):
    _, sock, rep, _ = runs
    nodes = rep["nodes"]
    sent = nodes["imu_can"]["frames_sent"]
    # 200 Hz x 7 frames over the run (tolerance: the first and last sample, 14 frames)
    assert abs(sent - 200 * 7 * DURATION_S) <= 14, sent
    assert nodes["imu_can"]["send_errors"] == 0
    assert nodes["recorder"]["wires"]["can"]["frames"] == sent
    can = nodes["nav_computer"]["wires"]["can"]
    assert can["frames_received"] == sent and can["frames_accepted"] == sent
    assert can["lost_samples"] == 0 and can["frames_rejected"] == 0
    assert nodes["imu_can"]["can_bus"]["interface"] == "socketcan"
    for node in ("recorder", "nav_computer"):
        (line,) = bus_lines(sock, node)
        assert line["received"] == sent and line["kernel_drops"] == 0, (node, line)
        assert line["errors"] == "none", (node, line)
    print(f"\nIMU sent {sent}, recorder logged {nodes['recorder']['wires']['can']['frames']}, "
          f"nav decoded {can['frames_accepted']} frames; kernel drops 0", file=sys.stderr)


def test_same_seed_same_bytes_on_both_transports(runs):
    loop, sock, _, _ = runs
    nav = sorted(p.name for p in sock.glob("nav_*.csv")) + \
        sorted(p.name for p in sock.glob("innovations_*.csv"))
    assert len(nav) == 2, nav  # the live estimator's solution and innovations
    assert nav == sorted(p.name for p in loop.glob("nav_*.csv")) + \
        sorted(p.name for p in loop.glob("innovations_*.csv"))
    compared = list(WIRES) + nav
    differ = [n for n in compared if (loop / n).read_bytes() != (sock / n).read_bytes()]
    assert not differ, f"differ between loopback and socketcan: {differ}"
    assert all((sock / n).stat().st_size > 0 for n in compared)
    print(f"\nbyte-identical on both transports: {', '.join(compared)}", file=sys.stderr)


def test_candump_on_the_live_bus_equals_can_log_and_cantools_reads_it(runs):
    _, sock, _, dump = runs
    live, logged = frames_of(dump), frames_of(sock / "can.log")
    assert len(logged) > 0 and live == logged
    dbc = REPO_ROOT / "archytas" / "contracts" / "imu_can" / "imu_can.dbc"
    head = "\n".join(dump.read_text().splitlines()[:70]) + "\n"  # ten samples
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", str(dbc)], input=head,
                         capture_output=True, text=True, timeout=60, check=True).stdout
    for name in ("IMU_TIME(", "IMU_ACCEL_XY(", "IMU_STATUS("):
        assert out.count(name) == 10, (name, out[:2000])


class _LinkFlapper:
    """Takes vcan0 down once the bench clock reaches ``after_sim_s`` and brings it up once the
    bench clock has advanced ``OUTAGE_SIM_S`` past the last IMU sample that went through: the
    outage is defined and measured on the simulated clock, whatever the host's speed.

    The bench clock is the IMU's lockstep ack (``archytas/clock/ack/imu_can``, read over Zenoh as
    the launcher's login: the ACL lets it hear acks): the sim time up to which the IMU has sent
    (or, link down, tried to send) its frames.  It goes on while the link is down: the IMU's
    sends fail at once (ENETDOWN, counted) and the nav computer acks the IMU's clock when no
    frame is pending, so the lockstep does not wait for frames that cannot come.  If it did stop
    (a bench stalled), the link comes up after ``STALL_WALL_S`` of wall time and ``error`` says
    so.  The last sample before the outage is the newest IMU_TIME frame this node's own socket
    received, read after the link went down (the kernel reports ENETDOWN once, then hands out
    what it had queued); the first one after is the first IMU_TIME frame after the link is up."""

    STALL_WALL_S = 120.0  # the bench clock not advancing while down: not a link fault any more

    def __init__(self, run_dir: Path, endpoint: str, start_gps_s: float,
                 after_sim_s: float = 1.0) -> None:
        self.run_dir, self.endpoint, self.start_gps_s = run_dir, endpoint, start_gps_s
        self.after_sim_s = after_sim_s
        self.error: str | None = None
        # measured (sim s since the scenario start; wall s): filled by the thread
        self.ack_at_down: tuple[float, float] | None = None  # IMU ack before / after the ioctl
        self.last_before_s: float | None = None  # newest IMU sample received before the outage
        self.ack_at_up: tuple[float, float] | None = None
        self.first_after_s: float | None = None  # first IMU sample received after it
        self.down_wall_s: float | None = None
        self.rate_before: float | None = None  # sim s per wall s, the 0.5 s of sim before
        self.rate_down: float | None = None  # the same while the link was down
        self._ack = -1.0
        self._acks: list[tuple[float, float]] = []  # (wall, ack)
        self._cv = threading.Condition()
        self._bus = open_can_bus("socketcan", CHANNEL)
        self._session = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_ack(self, sample) -> None:
        from archytas.contracts.clock import Ack

        t = Ack.decode(sample.payload.to_bytes()).sim_time_s
        with self._cv:
            if t > self._ack:
                self._ack = t
                self._acks.append((time.monotonic(), t))
                self._cv.notify_all()

    def _wait_ack(self, sim_s: float, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self._ack < sim_s:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 1.0))
            return True

    def _rate(self, w0: float, w1: float) -> float | None:
        """Sim s per wall s of the IMU's acks between two wall times."""
        with self._cv:
            pts = [(w, t) for w, t in self._acks if w0 <= w <= w1]
        if len(pts) < 2 or pts[-1][0] <= pts[0][0]:
            return None
        return (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0])

    def _read_until_ack(self, clock: SampleClock, sim_s: float, timeout_s: float) -> bool:
        """Read this node's socket (the newest IMU_TIME in ``clock``) until the IMU has acked
        ``sim_s``: no backlog left to read when the link goes down."""
        deadline = time.monotonic() + timeout_s
        while self._ack < sim_s:
            if time.monotonic() > deadline:
                return False
            m = self._bus.recv(0.05)
            if m is not None:
                clock.update(m)
        return True

    def _drain_after_down(self, clock: SampleClock) -> float | None:
        """Every frame still queued on this node's socket once the link is down: the kernel
        reports ENETDOWN at the first receive (sock_error before the queue), then hands out what
        it had queued; the first empty receive after that ends it (no frame can arrive while
        the link is down).  The newest IMU_TIME's sample time (GPS s)."""
        errors0 = self._bus.link_down_events
        empty = 0
        while empty < 25:  # no ENETDOWN in 5 s of empty receives: take what was read
            n = self._bus.link_down_events
            m = self._bus.recv(0.2)
            if m is not None:
                clock.update(m)
                empty = 0
            elif self._bus.link_down_events == n:
                if n > errors0:
                    break
                empty += 1
        return clock.t_s

    def _run(self) -> None:
        from archytas.bus.acl import read_login
        from archytas.bus.zenoh_bus import open_client
        from archytas.contracts import keys
        from tests.helpers.vcan import set_link

        went_down = False
        try:
            users = self.run_dir / "zenoh" / "users.txt"  # written when the bench is made
            deadline = time.monotonic() + FIRST_FRAME_WAIT_S
            while not users.exists():
                if time.monotonic() > deadline:
                    self.error = "the bench wrote no zenoh login"
                    return
                time.sleep(0.1)
            user, password = read_login(self.run_dir, "launcher")
            self._session = open_client(self.endpoint, user=user, password=password, retries=600)
            self._session.declare_subscriber(keys.ack_key("imu_can"), self._on_ack)
            clock = SampleClock()
            if not self._read_until_ack(clock, self.after_sim_s, FIRST_FRAME_WAIT_S):
                self.error = f"the bench clock never reached {self.after_sim_s} s"
                return
            a0 = self._ack
            w_down = time.monotonic()
            set_link(CHANNEL, up=False)
            went_down = True
            self.ack_at_down = (a0, self._ack)
            self.rate_before = self._rate(w_down - 5.0, w_down)
            last = self._drain_after_down(clock)
            if last is None:
                self.error = "no IMU_TIME frame before the outage"
                return
            self.last_before_s = last - self.start_gps_s
            if not self._wait_ack(self.last_before_s + OUTAGE_SIM_S, self.STALL_WALL_S):
                self.error = (f"the bench clock stopped while the link was down: IMU ack "
                              f"{self._ack:.3f} s after {self.STALL_WALL_S} s wall, wanted "
                              f"{self.last_before_s + OUTAGE_SIM_S:.3f} s")
            b0 = self._ack
            w_up = time.monotonic()
            set_link(CHANNEL, up=True)
            went_down = False
            self.down_wall_s = w_up - w_down
            self.ack_at_up = (b0, self._ack)
            self.rate_down = self._rate(w_down, w_up)
            t0 = clock.t_s
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                m = self._bus.recv(1.0)
                if m is not None and clock.update(m) != t0:
                    assert clock.t_s is not None
                    self.first_after_s = clock.t_s - self.start_gps_s
                    break
        except Exception as exc:  # noqa: BLE001 -- reported by the fixture, never lost
            self.error = f"flapper: {type(exc).__name__}: {exc}"
        finally:
            if went_down:
                set_link(CHANNEL, up=True)

    def close(self) -> None:
        self._thread.join(60.0)
        self._bus.shutdown()
        if self._session is not None:
            self._session.close()

    def summary(self) -> str:
        return (f"link down at IMU ack {self.ack_at_down}, last sample {self.last_before_s}, up "
                f"at IMU ack {self.ack_at_up}, first sample after {self.first_after_s} (sim s); "
                f"{self.down_wall_s} s wall; bench rate {self.rate_before} sim/wall before, "
                f"{self.rate_down} down")


def _gap(can_log: Path) -> tuple[float, float]:
    """(last complete sample time before, first after) the largest gap between complete samples
    in can.log (GPS s): the link may go down or come up in the middle of a sample.  A sample
    whose IMU_TIME frame was refused is incomplete; its later frames carry the previous sample's
    time (SampleClock), so a complete sample has seven frames or more at its time."""
    per_t: dict[float, int] = {}
    for line in can_log.read_text().splitlines():
        t = float(line[1:line.index(")")])
        per_t[t] = per_t.get(t, 0) + 1
    ts = sorted(t for t, n in per_t.items() if n >= 7)
    i = max(range(1, len(ts)), key=lambda k: ts[k] - ts[k - 1])
    return ts[i - 1], ts[i]


@pytest.fixture(scope="module")
def flap_run(tmp_path_factory):
    if os.geteuid() != 0:
        pytest.skip("taking vcan0 down needs root (CAP_NET_ADMIN)")
    from archytas.app.launcher import free_port
    from archytas.scenario import load_scenario

    tmp = tmp_path_factory.mktemp("flap")
    sc_path = scenario_file(tmp)
    start_gps_s = load_scenario(sc_path).time.start_gps.seconds
    port = free_port()
    run_dir = tmp / "flap"
    flap = _LinkFlapper(run_dir, f"tcp/127.0.0.1:{port}", start_gps_s)
    try:
        rep = run_bench(sc_path, run_dir, "socketcan", FLAP_RUN_S, zenoh_port=port)
    finally:
        flap.close()
    print(f"\n{flap.summary()}", file=sys.stderr)
    assert flap.error is None, (flap.error, flap.summary())
    assert flap.last_before_s is not None and flap.first_after_s is not None, flap.summary()
    last_s, back_s = _gap(run_dir / "can.log")
    nav = rep["nodes"]["nav_computer"]
    imu_events = [(round(e["gps_s"] - start_gps_s, 3), e["text"]) for e in nav["events"]
                  if "IMU" in e["text"]]
    outage_s = back_s - last_s
    print(f"outage {outage_s:.3f} s sim (can.log: last sample {last_s - start_gps_s:.3f} s, "
          f"first after {back_s - start_gps_s:.3f} s) in {flap.down_wall_s:.2f} s wall; IMU "
          f"events {imu_events}; {rep['nodes']['imu_can']['send_errors']} frames refused by the "
          f"link", file=sys.stderr)
    # the recorder's can.log and the flapper's own socket agree on where the outage lies: the
    # last sample's IMU_TIME may have gone through with the rest of its frames refused (then the
    # last complete sample is one before: tolerance one sample, 5 ms)
    assert -1e-6 <= flap.last_before_s - (last_s - start_gps_s) <= 0.005 + 1e-6, flap.summary()
    assert abs(flap.first_after_s - (back_s - start_gps_s)) <= 1e-6, flap.summary()
    # the outage on the bench clock: at least OUTAGE_SIM_S (the link comes up only once the IMU
    # has acknowledged the sim time last sample + OUTAGE_SIM_S, and it acks only what it has sent
    # or tried to send), at most OUTAGE_SIM_S + REACTION_MAX_S (the bench time the IMU moves on
    # between that ack and its first frame through: the ack's way to the flapper and the ioctl)
    assert OUTAGE_SIM_S - 1e-6 <= outage_s <= OUTAGE_SIM_S + REACTION_MAX_S, (
        outage_s, flap.summary(), imu_events)
    lost = [e for e in nav["events"] if e["text"].startswith("IMU lost")]
    regained = [e for e in nav["events"] if e["text"].startswith("IMU regained")]
    return run_dir, rep, last_s, back_s, lost, regained


def test_link_down_up_mid_run_flagged_counted_and_recovered(flap_run):
    run_dir, rep, last_s, back_s, lost, regained = flap_run
    nodes = rep["nodes"]
    nav = nodes["nav_computer"]
    # THEN one "IMU lost" and one "IMU regained": flagged within 1 s of the last sample (the
    # fault catalogue's bound for a silent CAN bus, tests/faults/test_bench_faults.py) ...
    assert len(lost) == 1 and len(regained) == 1, nav["events"]
    assert IMU_LOST_AFTER_S < lost[0]["gps_s"] - last_s <= 1.0
    # ... and cleared at the first sample after the outage (tolerance: one sample, 5 ms)
    assert 0.0 <= regained[0]["gps_s"] - back_s <= 0.005 + 1e-6, (regained, back_s)
    # the frames the link refused were counted at the sender; everything sent arrived
    sent = nodes["imu_can"]["frames_sent"]
    assert nodes["imu_can"]["send_errors"] > 0
    assert nodes["imu_can"]["can_bus"]["errors"] == {"tx_ENETDOWN": nodes["imu_can"]["send_errors"]}
    assert nodes["recorder"]["wires"]["can"]["frames"] == sent
    assert nav["wires"]["can"]["frames_received"] == sent
    # the samples between the last one before and the first one after; one more when the link
    # went down between two frames of a sample: that cut sample is dropped as partial at "IMU
    # lost" and counted lost too (CI run 8 of session 7: 125 for 124 between)
    between = round((back_s - last_s) * 200) - 1
    assert nav["wires"]["can"]["lost_samples"] in (between, between + 1)
    # one ENETDOWN per receiving socket, nothing repeated (a busy loop would count thousands)
    for node in ("recorder", "nav_computer"):
        (line,) = bus_lines(run_dir, node)
        assert line["errors"] == "{'ENETDOWN': 1}", (node, line)
        assert line["kernel_drops"] == 0


def test_link_down_flagged_within_the_watchdog_time(flap_run):
    """GIVEN vcan0 taken down mid-run THEN "IMU lost" 0.2-0.3 s after the last sample.  Late
    (0.24-0.475 s) while the IMU's acks, the nav computer's clock, could overtake its frames: the
    last sample's arrival was then judged on a clock already ahead of it.  Since the acks carry
    the IMU's frame count (nav_computer.live): 0.205-0.21 s in four guest runs
    (docs/socketcan.md)."""
    _, _, last_s, _, lost, _ = flap_run
    assert lost, "no IMU lost flag"
    alert_s = lost[0]["gps_s"] - last_s
    assert IMU_LOST_AFTER_S < alert_s <= IMU_LOST_AFTER_S + WATCHDOG_SLACK_S, alert_s
