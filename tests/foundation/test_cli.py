"""``archytas`` console script (archytas/app/cli.py): unknown or abbreviated flags are refused with
the subcommand's valid flags listed (exit 2, nothing started), every subcommand's ``--help`` works,
and ``archytas replay`` runs the nav computer on a run folder (the README's command).

Reference for "refused": argparse's own exit status 2 for a usage error; for replay, the output of
``nav_computer.replay.replay_run`` on the same folder (the function the command wraps)."""

from __future__ import annotations

import pytest

from archytas.app import cli


def _refused(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("argv, bad, listed", [
    (["run", "approach", "--sed", "3", "--profle", "modern"], "--sed 3 --profle modern",
     ["--seed", "--profile", "--out"]),
    (["up", "approach", "--mavlink", "14550"], "--mavlink", ["--mavlink-port"]),
    (["report", "runs/x", "--estimator", "ekf"], "--estimator", ["--help"]),
    (["scenarios", "--all"], "--all", ["--help"]),
])
def test_unknown_flags_refused_with_the_valid_ones(argv, bad, listed, capsys):
    # GIVEN a misspelt flag WHEN the command is parsed THEN usage error naming it and the valid set
    err = _refused(argv, capsys)
    assert f"unrecognized arguments: {bad}" in err, err
    assert f"valid options of 'archytas {argv[0]}'" in err, err
    for flag in listed:
        assert flag in err, err


def test_abbreviations_are_not_accepted(capsys):
    # --prof would silently mean --profile today and something else once --profile-x exists
    err = _refused(["run", "approach", "--prof", "modern"], capsys)
    assert "--prof" in err and "--profile" in err


def test_run_refuses_before_anything_starts(monkeypatch, capsys):
    started = []
    monkeypatch.setattr("archytas.app.launcher.run", lambda *a, **k: started.append(a))
    _refused(["run", "--seed", "3", "--duratoin", "5"], capsys)
    assert started == []


@pytest.mark.parametrize("sub", ["run", "up", "report", "scenarios", "replay", "campaign",
                                 "fault"])
def test_every_subcommand_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([sub, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage:"), out


def test_top_help_lists_examples(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "archytas replay runs/a3 --estimator complementary" in out
    for sub in ("run", "up", "report", "replay", "campaign", "fault", "scenarios"):
        assert sub in out


def test_delegated_subcommands_refuse_unknown_flags(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["replay", "runs/x", "--estimator", "ekf", "--estimatr", "ekf"])
    assert exc.value.code == 2
    assert "--estimatr" in capsys.readouterr().err
    assert cli.main(["fault", "inject", "--target", "imu_can", "--type", "spikes",
                     "--dry-rn"]) == 2
    assert "--dry-rn" in capsys.readouterr().err


def test_replay_not_a_run_folder(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path), "--estimator", "ekf"]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_replay_on_a_run_folder(tmp_path, capsys):
    from nav_computer.replay import replay_run
    from tests.helpers.nav_wiresim import WireSim, record_run_folder, scenario

    # GIVEN a run folder of 3 s of wires (the nav process tests' simulator)
    sc = scenario()
    run = tmp_path / "run"
    record_run_folder(run, WireSim(sc).wires(3.0), sc)
    # WHEN `archytas replay RUN --estimator ekf --out OUT`
    assert cli.main(["replay", str(run), "--estimator", "ekf", "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr().out.strip()
    # THEN it printed the solution it wrote, and that file is the library call's, byte for byte
    assert printed == str(tmp_path / "o" / "nav_ekf.csv")
    ref = replay_run(run, "ekf", tmp_path / "ref")
    got = (tmp_path / "o" / "nav_ekf.csv").read_bytes()
    assert got == ref.read_bytes() and got.count(b"\n") > 50


def test_replay_bad_estimator_is_a_configuration_error(tmp_path, capsys):
    from tests.helpers.nav_wiresim import WireSim, record_run_folder, scenario

    sc = scenario()
    run = tmp_path / "run"
    record_run_folder(run, WireSim(sc).wires(0.5), sc)
    assert cli.main(["replay", str(run), "--estimator", "kalmann"]) == 2
    err = capsys.readouterr().err
    assert "kalmann" in err and "ekf" in err, err
