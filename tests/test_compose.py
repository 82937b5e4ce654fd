"""docker-compose.yml against the bench's topology, the image recipe, and the real bring-up.

References: archytas/topology.py is the one process table (the launcher starts exactly its NODES);
the Compose specification (services, network_mode, variable interpolation ``${VAR:-default}`` /
``${VAR-default}``) as implemented by docker-compose 1.29 (``docker-compose config``), which
resolves the file independently of archytas.app.compose.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import threading
import tomllib
from pathlib import Path

import pytest

from archytas.app import compose
from archytas.topology import FLIGHT, NODES, lockstep_nodes

REPO = compose.REPO_ROOT
DOCKER_COMPOSE = shutil.which("docker-compose")
needs_docker_compose = pytest.mark.skipif(
    DOCKER_COMPOSE is None,
    reason="docker-compose binary not installed "
           "(apt-get install docker-compose; ci/compose-smoke.sh does)",
)


def _load_yaml(path: Path) -> dict:
    yaml = pytest.importorskip("yaml", reason="PyYAML (test extra) not installed")
    return yaml.safe_load(path.read_text())


# ------------------------------------------------------------------------ generated == checked in


def test_checked_in_compose_files_are_what_topology_generates():
    diffs = compose.stale()
    assert not diffs, ("stale compose files; run `python -m archytas.app.compose --write`:\n"
                       + "\n".join(diffs))


def test_check_fails_with_a_diff_when_the_file_differs_and_write_repairs_it(
        tmp_path, monkeypatch, capsys):
    main_path, can_path = tmp_path / "docker-compose.yml", tmp_path / "docker-compose.socketcan.yml"
    main_path.write_text(compose.render().replace('"archytas.bus.router"', '"archytas.bus.other"'))
    can_path.write_text(compose.render_socketcan())
    monkeypatch.setattr(compose, "GENERATED",
                        ((main_path, compose.render), (can_path, compose.render_socketcan)))
    assert compose.main(["--check"]) == 1
    out = capsys.readouterr().out
    assert '-    command: ["python", "-m", "archytas.bus.other"]' in out
    assert '+    command: ["python", "-m", "archytas.bus.router"]' in out
    assert compose.main(["--write"]) == 0
    assert compose.main(["--check"]) == 0
    assert main_path.read_text() == compose.render()


# ------------------------------------------------------------- the same topology as the launcher


def test_every_topology_node_is_one_service_with_its_module_and_nothing_else():
    doc = _load_yaml(compose.COMPOSE_PATH)
    services = doc["services"]
    assert list(services) == [n.name for n in NODES]  # same names, same order, no extra service
    for n in NODES:
        assert services[n.name]["command"][:3] == ["python", "-m", n.module], n.name


def test_services_share_one_image_host_networking_and_no_restart():
    doc = _load_yaml(compose.COMPOSE_PATH)
    services = doc["services"].values()
    assert {s["image"] for s in services} == {compose.IMAGE}
    # built once (by the first service), never pulled by the others
    built = [name for name, s in doc["services"].items() if "build" in s]
    assert built == [NODES[0].name]
    assert doc["services"][built[0]]["build"] == {
        "context": ".", "dockerfile": "Dockerfile",
        "args": {"BASE": "${ARCHYTAS_BASE_IMAGE:-localhost/bookworm-py}"}}
    assert all(s["pull_policy"] == "never"
               for name, s in doc["services"].items() if name not in built)
    assert all(s["network_mode"] == "host" for s in services)
    assert all(s["restart"] == "no" for s in services)  # a string, not YAML 1.1's boolean false
    assert not any("ports" in s for s in services)  # host networking: every port is the node's own


def test_flight_node_waits_for_the_lockstep_nodes_the_launcher_would_register():
    doc = _load_yaml(compose.COMPOSE_PATH)
    cmd = doc["services"][FLIGHT.name]["command"]
    i = cmd.index("--lockstep-nodes")
    default = re.fullmatch(r"\$\{ARCHYTAS_LOCKSTEP_NODES-(.*)\}", cmd[i + 1]).group(1)
    assert default.split(",") == lockstep_nodes()


@needs_docker_compose
def test_docker_compose_validates_the_file():
    r = subprocess.run([DOCKER_COMPOSE, "-f", str(compose.COMPOSE_PATH), "config", "-q"],
                       capture_output=True, text=True, cwd=REPO, timeout=60, check=False)
    assert r.returncode == 0, r.stderr


def _resolved(env: dict[str, str], *files: Path) -> dict:
    """docker-compose's own interpolation of the files (an implementation independent of ours)."""
    yaml = pytest.importorskip("yaml", reason="PyYAML not installed")
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("ARCHYTAS_", "CAN_"))}
    args = [DOCKER_COMPOSE] + [a for f in files for a in ("-f", str(f))] + ["config"]
    r = subprocess.run(args, capture_output=True, text=True, cwd=REPO, timeout=60,
                       env={**clean, **env}, check=False)
    assert r.returncode == 0, r.stderr
    return yaml.safe_load(r.stdout)["services"]


@needs_docker_compose
def test_environment_defaults_are_realtime_loopback_and_overridable():
    s = _resolved({}, compose.COMPOSE_PATH)
    env = s["nav_computer"]["environment"]
    # defaults of the run-time conventions (helpers/common.md): realtime for `up`-style use
    assert env["ARCHYTAS_MODE"] == "realtime"
    assert env["ARCHYTAS_ZENOH"] == "tcp/127.0.0.1:7447"
    assert env["ARCHYTAS_MAVLINK_PORT"] == "14550"
    assert env["ARCHYTAS_DASHBOARD_PORT"] == "8765"
    assert env["ARCHYTAS_RUN_DIR"] == "/runs/compose"
    assert env["CAN_INTERFACE"] == "archytas_loopback"
    assert env["ARCHYTAS_SEED"] == ""  # empty: the scenario file decides
    flight = s[FLIGHT.name]["command"]
    assert flight[flight.index("--lockstep-nodes") + 1] == ",".join(lockstep_nodes())

    s = _resolved({"ARCHYTAS_MODE": "fast", "ARCHYTAS_DURATION_S": "10", "ARCHYTAS_RUN_NAME": "x",
                   "ARCHYTAS_ZENOH": "tcp/127.0.0.1:17447", "ARCHYTAS_LOCKSTEP_NODES": ""},
                  compose.COMPOSE_PATH)
    for name, svc in s.items():
        env = svc["environment"]
        assert (env["ARCHYTAS_MODE"], env["ARCHYTAS_DURATION_S"], env["ARCHYTAS_RUN_DIR"],
                env["ARCHYTAS_ZENOH"]) == ("fast", "10", "/runs/x", "tcp/127.0.0.1:17447"), name
    flight = s[FLIGHT.name]["command"]
    assert flight[flight.index("--lockstep-nodes") + 1] == ""  # set-but-empty: a partial stack


@needs_docker_compose
def test_socketcan_override_moves_only_the_can_nodes_to_vcan0():
    s = _resolved({}, compose.COMPOSE_PATH, compose.SOCKETCAN_PATH)
    for n in NODES:
        env = s[n.name]["environment"]
        want = ("socketcan", "vcan0") if n.uses_can else ("archytas_loopback", "")
        assert (env["CAN_INTERFACE"], env["CAN_CHANNEL"]) == want, n.name


# ------------------------------------------------------------------------------------ the image


def test_dockerfile_copies_every_package_and_the_scenarios():
    """pyproject's package list is what `pip install .` ships; each must be in the image."""
    text = (REPO / "Dockerfile").read_text()
    copied = set(re.findall(r"^COPY (\S+) \./\1$", text, flags=re.MULTILINE))
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    tops = {p.rstrip("*").rstrip(".") for p in include}
    assert tops | {"scenarios"} <= copied
    assert re.search(r"^ARG BASE=localhost/bookworm-py$", text, flags=re.MULTILINE)
    assert re.search(r"^FROM \$\{BASE\}$", text, flags=re.MULTILINE)
    ignored = (REPO / ".dockerignore").read_text().split()
    assert ".ci-work" in ignored and "runs" in ignored  # podman's storage must not be build context


# ------------------------------------------------------------------------- probe and finalize


def _probe_run(tmp_path, done_first: bool, drain_max_s: float = 10.0):
    """In-process router on a free port; the probe in a thread; 500 truth samples (t = 0 ..
    2.495 s) and Done(2.495), Done after them or (``done_first``) before them, which is how the
    probe's two callback threads can see them (Done handled while truth is still delivered)."""
    import json
    import socket

    import zenoh

    from archytas.bus.zenoh_bus import open_client, reliable_publisher, router_config
    from archytas.contracts import keys
    from archytas.contracts.clock import Done
    from archytas.contracts.truth import TruthState, encode_truth

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    router = zenoh.open(router_config(endpoint))
    out = tmp_path / "probe.json"
    result = {}
    t = threading.Thread(target=lambda: result.setdefault(
        "rc", compose.probe(endpoint, out, 30.0, drain_max_s=drain_max_s)))
    pub_session = open_client(endpoint)
    try:
        # wait (event, not sleep) until the probe's subscriptions have reached the router
        matching, done_matching = threading.Event(), threading.Event()
        pub = reliable_publisher(pub_session, keys.TRUTH)
        done_pub = reliable_publisher(pub_session, keys.CLOCK_DONE)
        listeners = [pub.declare_matching_listener(lambda st: st.matching and matching.set()),
                     done_pub.declare_matching_listener(
                         lambda st: st.matching and done_matching.set())]
        t.start()
        assert matching.wait(20.0) and done_matching.wait(20.0), "probe never subscribed"
        if done_first:
            done_pub.put(Done(499 * 0.005).encode())
        zero = (0.0, 0.0, 0.0)
        for i in range(500):
            st = TruthState(i * 0.005, 2300, 1000.0 + i * 0.005, 0.1, 0.2, 10.0, zero, zero, zero,
                            0.1, 0.2, 11.0, zero, zero, 0.0, 0.0, 0.0, zero, zero, zero,
                            30.0, 0.0, 0.5, False, 0)
            pub.put(encode_truth(st))
        if not done_first:
            done_pub.put(Done(499 * 0.005).encode())
        t.join(40.0)
        for li in listeners:
            li.undeclare()
    finally:
        pub_session.close()
        router.close()
    return result.get("rc"), json.loads(out.read_text())


@pytest.mark.integration
@pytest.mark.parametrize("done_first", [False, True], ids=["done-after", "done-overtakes"])
def test_probe_counts_every_truth_sample_until_done(tmp_path, done_first):
    """500 samples then Done: the probe must count all 500, also when Done is handled before
    the truth published ahead of it (the race of two callback threads, made certain here)."""
    rc, stats = _probe_run(tmp_path, done_first)
    assert rc == 0
    assert (stats["samples"], stats["decode_errors"], stats["non_increasing"]) == (500, 0, 0)
    assert stats["done_seen"] and stats["complete"]
    assert stats["last_t_s"] == pytest.approx(499 * 0.005, abs=1e-12)


def test_finalize_writes_the_scenario_as_run_and_report_json(tmp_path, monkeypatch):
    import json

    from archytas.scenario import load_scenario

    monkeypatch.setenv("ARCHYTAS_SCENARIO", "half-doublet")
    monkeypatch.setenv("ARCHYTAS_DURATION_S", "12")
    monkeypatch.setenv("ARCHYTAS_SEED", "7")
    run = tmp_path / "run"
    assert compose.main(["finalize", "--run-dir", str(run), "--wall-s", "2.5"]) == 0
    sc = load_scenario(str(run / "scenario.toml"))
    assert (sc.name, sc.seed, sc.duration_s) == ("half-doublet", 7, 12.0)  # the env overrides
    rep = json.loads((run / "report.json").read_text())
    assert (rep["scenario"], rep["seed"], rep["wall_s"]) == ("half-doublet", 7, 2.5)


# ------------------------------------------------------------------------ the real bring-up


@pytest.mark.compose
@pytest.mark.bench
@pytest.mark.timeout(2400)  # the smoke script's own limit is 1800 s
@pytest.mark.skipif(os.environ.get("ARCHYTAS_COMPOSE_TEST") != "1",
                    reason="set ARCHYTAS_COMPOSE_TEST=1 (root, Debian 12; builds the image with "
                           "podman: ~45 s warm, ~3 min from scratch)")
def test_compose_smoke():
    r = subprocess.run(["bash", str(REPO / "ci" / "compose-smoke.sh")], cwd=REPO, timeout=1800,  # noqa: S607
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    assert "compose-smoke: PASS" in r.stdout
