"""benchmarks/vo.py: seed parsing and the per-profile summary over seeds."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import vo  # noqa: E402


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
