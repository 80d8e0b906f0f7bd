"""experiments/noise_floor.py: the VO benchmark's sensitivity to a negligible perturbation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments import noise_floor


def test_summary_is_per_profile_over_log_ratios():
    pairs = [
        ("fast_300f_480x360_s1", 0.2, 0.6),  # 3x worse
        ("fast_300f_480x360_s2", 0.3, 0.1),  # 3x better
        ("fast_300f_480x360_s3", 0.4, 0.4),
        ("handheld_300f_480x360_s1", 0.1, 0.12),
        ("kitti00_0100_0119", 0.2, 0.2),
    ]
    groups = {g["profile"]: g for g in noise_floor.summary(pairs)}
    assert set(groups) == {"fast", "handheld", "kitti00_0100_0119"}
    fast = groups["fast"]
    assert fast["runs"] == 3
    assert fast["geo_mean_ratio"] == pytest.approx(1.0)
    assert fast["log_ratio_sd"] == pytest.approx(math.log(3.0))  # logs ln3, -ln3, 0
    assert fast["moved_2x"] == pytest.approx(2 / 3)
    half = 2 * math.log(3.0) / math.sqrt(3)
    assert fast["band"] == pytest.approx([math.exp(-half), math.exp(half)])
    assert math.isnan(groups["handheld"]["log_ratio_sd"])  # one run: no spread


def test_perturbed_odometry_adds_noise_and_restores_update(monkeypatch):
    from vo_front.odometry import Odometry

    seen = []
    monkeypatch.setattr(Odometry, "update", lambda self, t, ids, px, nrm: seen.append(nrm))
    odo = type("Stub", (), {"focal": 100.0})()
    nrm = np.zeros((2000, 2))
    with noise_floor.perturbed_odometry(0.5, seed=3):
        Odometry.update(odo, 0.0, np.arange(2000), nrm * 0, nrm)
    Odometry.update(odo, 0.1, np.arange(2000), nrm * 0, nrm)
    noisy, plain = seen
    assert np.std(noisy * 100.0) == pytest.approx(0.5, rel=0.05)  # px at the focal length
    assert not plain.any()  # outside the context the odometry sees the input as it is


def test_run_on_a_rendered_sequence(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "fast_20f_240x180_s0",
        SyntheticConfig(frames=20, width=240, height=180, profile="forward"),
    )
    out = tmp_path / "noise.json"
    argv = [str(seq), "--trackers", "klt", "--out", str(tmp_path / "runs"), "--json", str(out)]
    assert noise_floor.main(argv) == 0
    printed = capsys.readouterr().out
    assert "| fast_20f_240x180_s0 | klt |" in printed and "geometric-mean ratio" in printed
    doc = json.loads(out.read_text())
    (run,) = doc["runs"]
    assert run["ate_percent"] > 0 and run["perturbed"] > 0
    assert doc["summary"][0]["profile"] == "fast" and doc["summary"][0]["runs"] == 1
    assert (tmp_path / "runs" / "fast_20f_240x180_s0__klt__noise" / "trajectory.txt").exists()

    # --set reaches both runs (their config.yaml), as it does in vo.py
    argv += ["--set", "frontend.anchor_max_age=7"]
    assert noise_floor.main(argv) == 0
    for name in ("fast_20f_240x180_s0__klt", "fast_20f_240x180_s0__klt__noise"):
        assert "anchor_max_age: 7" in (tmp_path / "runs" / name / "config.yaml").read_text()


def test_bad_baseline_is_a_clear_error(tmp_path):
    bad = tmp_path / "vo.json"
    bad.write_text("not json")
    with pytest.raises(SystemExit, match=r"--baseline .*vo\.json"):
        noise_floor.main(["--baseline", str(bad)])
