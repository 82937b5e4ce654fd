"""Campaigns on a Dask LocalCluster of 2 worker processes (127.0.0.1, no dashboard) running the
whole bench: the shortest scenario (half-doublet) cut to a few seconds, no replays.

GIVEN 4 seeds run 2 at a time on 2 workers, THEN the campaign table equals 4 sequential
``launcher.run`` calls of the same seeds figure for figure (tolerance 0: fast mode makes a run a
function of its seed, so any cross-talk between concurrent runs would show); a resumed campaign
reruns only the seed whose run folder is incomplete; a worker killed mid-run has its run retried
and the campaign completes.  Run one at a time (2 cores): each test takes 1-4 minutes.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from archytas.app import campaign, campaign_table, launcher
from archytas.app.campaign_plan import build_plan
from archytas.app.campaign_worker import RESULT_FILE, figures_row

DURATION_S = 5.0  # the nav computer's first fix is at 2 s: 3 s of solution to evaluate
SWEEP = {"set": {"nav.replays": []}}
OVERRIDES = {"duration_s": DURATION_S}


@pytest.fixture(scope="module")
def client():
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 2}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               host="127.0.0.1", scheduler_port=0, dashboard_address=None,
                               silence_logs=40)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _procs_in(folder) -> list[str]:
    """Processes whose working directory is inside ``folder`` (the launcher starts every node in
    its run folder)."""
    root = str(folder.resolve())
    out = []
    for p in Path("/proc").glob("[0-9]*"):
        try:
            cwd = os.readlink(p / "cwd").removesuffix(" (deleted)")
        except OSError:
            continue
        if cwd.startswith(root + os.sep):
            out.append(f"{p.name} {cwd} {(p / 'cmdline').read_bytes()[:80]!r}")
    return out


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.fixture(scope="module")
def four_seeds(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("camp4")
    t0 = time.monotonic()
    c = campaign.run_campaign("half-doublet", 4, out, overrides=OVERRIDES, sweep=SWEEP,
                              client=client, progress=False)
    return out, c, time.monotonic() - t0


@pytest.mark.integration
@pytest.mark.bench
def test_two_workers_equal_four_sequential_runs_figure_for_figure(four_seeds, tmp_path):
    out, c, wall = four_seeds
    assert c["succeeded"] == 4 and c["failed"] == 0, c["failures"]
    rows = campaign_table.read_table(out / "campaign.parquet")
    assert [r["seed"] for r in rows] == [1994, 1995, 1996, 1997]
    workers = {r["meta.worker"] for r in rows}
    assert len(workers) == 2, workers  # both worker processes ran seeds
    # the reference: the same cell scenario, one run after the other, in this process
    plan = build_plan("half-doublet", 4, OVERRIDES, SWEEP)
    cell = plan.cells[0]
    (tmp_path / "cell.toml").write_text(cell.scenario_toml)
    seq = []
    for task in plan.tasks:
        d = tmp_path / task.run_name
        rep = launcher.run(str(tmp_path / "cell.toml"), d, {"seed": task.seed, "mode": "fast"},
                           progress=False)
        seq.append(figures_row(task, rep, d))
    cols = campaign_table.figure_columns(rows)
    assert set(cols) == set(campaign_table.figure_columns(seq))
    assert len(cols) > 50  # every figure of the evaluation, not a handful
    typed = campaign_table.typed_columns(seq)  # as the table stores them (ints, floats, strings)
    for i, r in enumerate(rows):
        diff = {k: (r[k], typed[k][1][i]) for k in cols if not _same(r[k], typed[k][1][i])}
        assert not diff, f"seed {r['seed']}: {diff}"
    # the CSV holds the same rows
    csv_text = (out / "campaign.csv").read_text().splitlines()
    assert len(csv_text) == 5 and csv_text[0].split(",")[:2] == ["cell", "seed"]
    print(f"MEASURED campaign of 4 seeds on 2 workers: {wall:.1f} s wall")


@pytest.mark.integration
@pytest.mark.bench
def test_resume_reruns_only_the_incomplete_seed(four_seeds, client):
    out, _, _ = four_seeds
    mtimes = {d.name: (d / "report.json").stat().st_mtime_ns for d in out.glob("run-s*")}
    (out / "run-s1996" / RESULT_FILE).unlink()  # as if its worker died before the last write
    c = campaign.run_campaign("half-doublet", 4, out, overrides=OVERRIDES, sweep=SWEEP,
                              client=client, progress=False)
    assert c["ran"] == ["run-s1996"]
    assert c["skipped"] == ["run-s1994", "run-s1995", "run-s1997"]
    for name in c["skipped"]:
        assert (out / name / "report.json").stat().st_mtime_ns == mtimes[name]
        assert len(list((out / ".attempts" / name).iterdir())) == 1  # a file per attempt
    assert (out / "run-s1996" / "report.json").stat().st_mtime_ns != mtimes["run-s1996"]
    assert c["succeeded"] == 4 and len(campaign_table.read_table(out / "campaign.parquet")) == 4
    # a different campaign into the same folder is refused, nothing submitted
    with pytest.raises(campaign.ConfigError, match="another scenario"):
        campaign.run_campaign("half-doublet", 4, out, overrides={"duration_s": 6.0}, sweep=SWEEP,
                              client=client, progress=False)


@pytest.mark.integration
@pytest.mark.bench
def test_worker_killed_mid_run_is_retried_and_the_campaign_completes(client, tmp_path):
    out = tmp_path / "camp"
    box: dict = {}

    def go():
        box["c"] = campaign.run_campaign("half-doublet", 2, out, overrides={**OVERRIDES,
                                         "seed": 40}, sweep=SWEEP, client=client,
                                         progress=False)

    th = threading.Thread(target=go)
    th.start()
    victim = out / "run-s40" / "logs" / "flight_dynamics.log"
    deadline = time.monotonic() + 120
    while not (victim.exists() and victim.stat().st_size > 0):  # the bench of seed 40 is up
        assert time.monotonic() < deadline, "seed 40 never started"
        time.sleep(0.2)
    pids = client.run(os.getpid)
    busy = [a for a, keys in client.processing().items() if any("run-s40-" in k for k in keys)]
    assert len(busy) == 1
    os.kill(pids[busy[0]], signal.SIGKILL)  # the worker process (the nanny restarts it)
    th.join(300)
    assert not th.is_alive()
    c = box["c"]
    assert c["succeeded"] == 2 and c["failed"] == 0, c["failures"]
    rows = {r["seed"]: r for r in campaign_table.read_table(out / "campaign.parquet")}
    assert rows[40]["meta.attempts"] == 2 and rows[41]["meta.attempts"] == 1
    # nothing of the killed attempt lives on (its nodes are reaped when their launcher is gone)
    assert _procs_in(out) == []
    res = json.loads((out / "run-s40" / RESULT_FILE).read_text())
    assert res["row"]["meta.attempts"] == 2 and rows[40]["complementary.samples"] > 0
    print(f"MEASURED killed worker {busy[0]} (pid {pids[busy[0]]}); run retried, campaign done")


@pytest.mark.integration
@pytest.mark.bench
def test_campaign_folder_as_an_fsspec_url(client, tmp_path):
    """GIVEN --out as a URL (file://, the same code path as s3:// or sftp://), THEN the run is
    made in the worker's scratch folder and uploaded, result last; the table and report land at
    the URL; the scratch copy is gone; a second call resumes from the URL."""
    from archytas.app.campaign_store import Store

    dest = tmp_path / "remote"
    url = f"file://{dest}"
    c = campaign.run_campaign("half-doublet", 1, url, overrides={**OVERRIDES, "seed": 60},
                              sweep=SWEEP, client=client, progress=False)
    assert c["succeeded"] == 1, c["failures"]
    for f in ("run-s60/report.json", f"run-s60/{RESULT_FILE}", "run-s60/nav_complementary.csv",
              "campaign.parquet", "campaign.csv", "campaign.md", "campaign_plan.json"):
        assert (dest / f).is_file(), f
    assert not (Store(url).local / "run-s60").exists()
    assert campaign_table.read_table(dest / "campaign.parquet")[0]["meta.run_dir"] == \
        f"{url}/run-s60"
    again = campaign.run_campaign("half-doublet", 1, url, overrides={**OVERRIDES, "seed": 60},
                                  sweep=SWEEP, client=client, progress=False)
    assert again["ran"] == [] and again["skipped"] == ["run-s60"]


WIRE_ALERT_S = 1.0  # docs/faults.md section 4: time to alert for the loss of a wire


@pytest.mark.integration
@pytest.mark.bench
def test_fault_sweep_reports_time_to_alert_per_cell(client, tmp_path):
    """GIVEN the rover's wire switched off at 3 s or at 4 s (a grid of one key, one seed each),
    THEN each cell's time to alert is measured from its own onset and lies within the documented
    1 s for a lost wire, and the per-cell table and heat map are written."""
    out = tmp_path / "sweep"
    off = [{"target": "gps_receiver", "type": "off", "start_s": 3.0, "duration_s": 2.0}]
    sweep = {"set": {"nav.replays": [], "faults": off}, "grid": {"faults.0.start_s": [3.0, 4.0]}}
    c = campaign.run_campaign("half-doublet", 1, out, overrides={"duration_s": 7.0}, sweep=sweep,
                              client=client, progress=False)
    assert c["succeeded"] == 2, c["failures"]
    rows = {r["p.faults.0.start_s"]: r for r in campaign_table.read_table(
        out / "campaign.parquet")}
    for onset in (3.0, 4.0):
        r = rows[onset]
        assert r["fault_onset_s"] == onset
        assert 0.0 < r["time_to_alert_s"] <= WIRE_ALERT_S, r["first_alarm"]
        assert r["first_alarm"].startswith("wire:")
    s = {x["params"]["faults.0.start_s"]: x for x in c["summary"]}
    assert s[3.0]["time_to_alert_s"]["alerted"] == 1 == s[3.0]["time_to_alert_s"]["with_fault"]
    assert s[4.0]["estimators"]["complementary"]["horizontal_max_m"] is not None
    assert c["heat_maps"] == ["campaign_heat_complementary.png"]
    assert (out / "campaign_heat_complementary.png").stat().st_size > 0
    assert "time to alert" in (out / "campaign.md").read_text()
    print("MEASURED time to alert, rover wire off: "
          + ", ".join(f"onset {k}: {v['time_to_alert_s']:.2f} s" for k, v in rows.items()))


@pytest.mark.integration
def test_a_second_process_gets_other_ports():
    """Leases taken in two processes at once for the same run index never share a port (the
    derived offset collides on purpose), and each process's CAN channel and MAVLink port carry
    only its own traffic."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=_lease_and_talk, args=(tag, q, barrier)) for tag in (1, 2)]
    for p in procs:
        p.start()
    got = [q.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(30)
        assert p.exitcode == 0
    a, b = sorted(got, key=lambda g: g["tag"])
    ports_a = {a["zenoh"], a["can_port"], a["mavlink"]}
    ports_b = {b["zenoh"], b["can_port"], b["mavlink"]}
    assert len(ports_a) == 3 and not ports_a & ports_b
    assert a["can_ids"] == [1] * 20 and b["can_ids"] == [2] * 20
    assert a["udp"] == [b"1"] * 20 and b["udp"] == [b"2"] * 20


def _lease_and_talk(tag: int, q, barrier) -> None:
    import socket

    import can

    from archytas.app.run_ports import PortLease
    from archytas.bus.can_loopback import LoopbackCanBus

    with PortLease(0) as ports:
        barrier.wait()  # both hold their leases now
        rx = LoopbackCanBus(ports.can_channel)
        tx = LoopbackCanBus(ports.can_channel)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", ports.mavlink_port))
        udp.settimeout(0.5)
        barrier.wait()  # both listening
        send = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(20):
            tx.send(can.Message(arbitration_id=tag, data=b"\x00", is_extended_id=False))
            send.sendto(str(tag).encode(), ("127.0.0.1", ports.mavlink_port))
        ids, dgrams = [], []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            m = rx.recv(0.1)
            if m is not None:
                ids.append(m.arbitration_id)
        try:
            while True:
                dgrams.append(udp.recv(16))
        except TimeoutError:
            pass
        barrier.wait()  # neither lets its ports go while the other still listens
        rx.shutdown()
        tx.shutdown()
        udp.close()
        send.close()
        q.put({"tag": tag, "zenoh": ports.zenoh_port,
               "can_port": int(ports.can_channel.rsplit(":", 1)[1]),
               "mavlink": ports.mavlink_port, "can_ids": ids, "udp": dgrams})

