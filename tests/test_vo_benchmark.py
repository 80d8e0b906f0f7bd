"""benchmarks/vo.py: seed parsing and the per-profile summary over seeds."""

from __future__ import annotations

import argparse

import pytest

from benchmarks import vo


def test_seed_takes_one_or_a_list():
    assert vo._seeds("4") == [4]
    assert vo._seeds("0,4,5") == [0, 4, 5]
    for bad in ("x", ",", "1,b"):
        with pytest.raises(argparse.ArgumentTypeError, match="--seed"):
            vo._seeds(bad)


def _row(seq, tracker, ate, pct, lost=0):
    return {
        "sequence": seq,
        "tracker": tracker,
        "ate_rmse": ate,
        "ate_percent_of_path": pct,
        "lost_frames": lost,
    }


def test_seed_summary_counts_wins_and_lost_frames_per_profile():
    rows = [
        _row("fast_300f_480x360_s0", "transformer", 0.02, 0.4),
        _row("fast_300f_480x360_s0", "klt", 0.03, 0.6, lost=1),
        _row("fast_300f_480x360_s4", "transformer", 0.05, 1.0, lost=2),
        _row("fast_300f_480x360_s4", "klt", 0.04, 0.8),
        _row("fast_300f_480x360_s5", "transformer", 0.01, 0.2),
        _row("fast_300f_480x360_s5", "klt", 0.02, 0.4),
        _row("tum_fr2_desk_20", "transformer", 0.003, 0.7),  # one sequence: no summary
        _row("tum_fr2_desk_20", "klt", 0.003, 0.7),
    ]
    text = vo.seed_summary(rows)
    assert text.splitlines() == [
        "- fast_300f_480x360 (3 seeds): median ATE 0.40 vs 0.60 % of path; "
        "transformer ATE <= klt on 2 of 3; lost frames 2 vs 1"
    ]
    assert vo.seed_summary(rows[:2]) == ""  # a single seed


def test_git_commit_marks_a_modified_tree(tmp_path, monkeypatch):
    import subprocess

    def git(*cmd):
        subprocess.run(["git", *cmd], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "a.txt").write_text("one\n")
    git("add", "a.txt")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "a")
    monkeypatch.setattr(vo, "ROOT", tmp_path)
    clean = vo._git_commit()
    assert len(clean) == 40 and not clean.endswith("-dirty")
    (tmp_path / "a.txt").write_text("two\n")
    assert vo._git_commit() == clean + "-dirty"
    monkeypatch.setattr(vo, "ROOT", tmp_path / "not_a_repo_at_all")
    (tmp_path / "not_a_repo_at_all").mkdir()
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    assert vo._git_commit() == ""


def test_config_and_set_reach_every_run(tmp_path):
    import json

    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=10, width=160, height=120, profile="handheld")
    )
    config = tmp_path / "run.yaml"
    config.write_text("frontend:\n  max_history: 16\n")
    out = tmp_path / "vo.json"
    sets = ["frontend.border_band=null"]
    argv = [str(seq), "--trackers", "klt", "--config", str(config), "--set", sets[0]]
    assert vo.main([*argv, "--out", str(tmp_path / "runs"), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    (run,) = doc["runs"]
    assert run["tracker"] == "klt" and run["config"]["tracker"]["name"] == "klt"
    assert run["config"]["frontend"]["max_history"] == 16
    assert run["config"]["frontend"]["border_band"] is None
    assert doc["meta"]["set"] == sets and doc["meta"]["config_file"] == str(config)
    assert doc["meta"]["config"]["frontend"]["border_band"] is None


def test_an_unknown_setting_stops_before_any_run(capsys):
    with pytest.raises(SystemExit) as exc:
        vo.main(["--no-real", "--no-rendered", "--set", "frontend.no_such_key=1"])
    assert exc.value.code == 2
    assert "frontend.no_such_key" in capsys.readouterr().err
