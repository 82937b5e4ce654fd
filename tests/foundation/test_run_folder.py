"""The run folder: a non-empty ``--out`` is refused unless ``--force`` (which sets the earlier
contents aside, unchanged); a failed run still leaves report.json saying why and a FAILED marker.
No process is started (the launcher's start is replaced where a failure is needed)."""

from __future__ import annotations

import json

import pytest

from archytas.app import cli, launcher
from archytas.app.launcher import NodeFailed, prepare
from archytas.scenario import ConfigError


def _stale(run_dir):
    (run_dir / "reports").mkdir(parents=True)
    (run_dir / "nav_ekf.csv").write_text("stale nav\n")
    (run_dir / "reports" / "nav_computer.json").write_text('{"stale": true}')


def test_non_empty_out_is_refused_and_left_untouched(tmp_path):
    # GIVEN a folder holding an earlier run
    run_dir = tmp_path / "run"
    _stale(run_dir)
    # WHEN it is given as --out without --force
    with pytest.raises(ConfigError, match=r"is not empty \(nav_ekf.csv, reports\).*--force"):
        prepare("half-doublet", run_dir, {})
    # THEN nothing in it changed
    assert sorted(p.name for p in run_dir.iterdir()) == ["nav_ekf.csv", "reports"]
    assert (run_dir / "nav_ekf.csv").read_text() == "stale nav\n"


def test_the_cli_refuses_a_non_empty_out_with_exit_code_2(tmp_path, capsys):
    run_dir = tmp_path / "run"
    _stale(run_dir)
    assert cli.main(["run", "half-doublet", "--out", str(run_dir), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err


def test_force_moves_the_earlier_contents_aside_unchanged(tmp_path):
    run_dir = tmp_path / "run"
    _stale(run_dir)
    sc, got = prepare("half-doublet", run_dir, {}, force=True)
    assert got == run_dir.resolve()
    prev = [p for p in run_dir.iterdir() if p.name.startswith("previous-")]
    assert len(prev) == 1
    assert (prev[0] / "nav_ekf.csv").read_text() == "stale nav\n"
    assert json.loads((prev[0] / "reports" / "nav_computer.json").read_text()) == {"stale": True}
    # only the new scenario file and the set-aside folder: nothing stale at the top level
    assert sorted(p.name for p in run_dir.iterdir()) == sorted([prev[0].name, "scenario.toml"])


def test_an_empty_existing_out_is_accepted(tmp_path):
    (tmp_path / "run").mkdir()
    _, run_dir = prepare("half-doublet", tmp_path / "run", {})
    assert (run_dir / "scenario.toml").exists()


def test_a_failed_run_leaves_a_report_and_a_failed_marker(tmp_path, monkeypatch):
    # GIVEN a bench whose start fails (a node dies at once)
    def start(self):
        raise NodeFailed("node 'imu_can' exited with code 3; last lines: boom")

    monkeypatch.setattr(launcher.Bench, "start", start)
    run_dir = tmp_path / "run"
    # WHEN the run is made
    with pytest.raises(NodeFailed):
        launcher.run("half-doublet", run_dir, {"duration_s": 2.0}, progress=False)
    # THEN report.json says it failed and why, and FAILED names the error
    rep = json.loads((run_dir / "report.json").read_text())
    assert rep["failed"] == {"error": "NodeFailed",
                             "message": "node 'imu_can' exited with code 3; last lines: boom"}
    assert rep["scenario"] == "half-doublet" and rep["navigation"] == {}
    assert (run_dir / "FAILED").read_text().startswith("run failed: NodeFailed\n")


def test_nodes_do_not_import_from_the_run_folder(tmp_path, monkeypatch):
    """A node's working directory is the run folder; a package placed there (here a fake
    ``archytas`` that would raise on import) must not shadow the bench's own."""
    from pathlib import Path

    from archytas.scenario import load_scenario
    from archytas.topology import NodeSpec

    repo = Path(launcher.__file__).resolve().parents[2]
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "path_probe.py").write_text(
        "import json, sys\nimport archytas\n"
        "print(json.dumps({'path': sys.path, 'archytas': archytas.__file__}))\n")
    run_dir = tmp_path / "run"
    (run_dir / "archytas").mkdir(parents=True)
    (run_dir / "archytas" / "__init__.py").write_text("raise SystemExit('shadowed')\n")
    (run_dir / "logs").mkdir()
    monkeypatch.setenv("PYTHONPATH", str(mods))
    bench = launcher.Bench(load_scenario("half-doublet"), run_dir, acl=False,
                           specs=[NodeSpec("probe", "path_probe", "sys.path probe", False)])
    child = bench._spawn(bench.specs[0])
    assert child.proc.wait(30) == 0, child.tail()
    out = json.loads(child.log_path.read_text().strip().splitlines()[-1])
    assert str(run_dir) not in out["path"] and "" not in out["path"]
    assert Path(out["archytas"]).resolve().is_relative_to(repo), out["archytas"]
