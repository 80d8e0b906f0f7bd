"""experiments/scale_drift.py: landmark depth against the rendered depth maps."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from experiments import scale_drift


def test_depth_ratio_is_estimated_over_true_depth():
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, -1.0]  # camera 1 unit behind the world origin
    result = SimpleNamespace(
        pose=pose,
        landmark_ids=np.array([7, 8, 9]),
        landmarks=np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 1.0], [0.0, 0.0, 5.0]]),
        tracks=SimpleNamespace(
            ids=np.array([7, 8, 5]), pixels=np.array([[2.0, 1.0], [3.0, 3.0], [0.0, 0.0]])
        ),
    )
    depth = np.full((4, 4), 2.0, np.float32)
    # 7: depth 4 over 2; 8: depth 2 over 2; 9 has no live track, track 5 no landmark
    assert scale_drift.depth_ratios(result, depth) == {7: 2.0, 8: 1.0}
    assert scale_drift.depth_ratios(SimpleNamespace(pose=None), depth) == {}


def test_run_on_a_rendered_sequence(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=20, width=240, height=180, profile="forward")
    )
    out = tmp_path / "drift.json"
    argv = [str(seq), "--tracker", "klt", "--every", "5", "--json", str(out)]
    assert scale_drift.main(argv) == 0
    assert capsys.readouterr().out.count("\n| ") == 4  # 4 rows of 5 frames below the header
    rows = json.loads(out.read_text())["frames"]
    assert len(rows) == 20
    scales = [r["scale"] for r in rows if r["scale"] is not None]
    assert scales and all(s > 0 for s in scales)
    assert max(scales) / min(scales) < 1.5  # a short forward run keeps its scale


def test_a_sequence_without_depth_is_a_clear_error(tmp_path, capsys):
    assert scale_drift.main([str(tmp_path / "nothing")]) == 2
    assert "scale_drift.py: error:" in capsys.readouterr().err


def test_truth_tracker_run_reports_the_odometry_alone(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=20, width=240, height=180, profile="forward")
    )
    out = tmp_path / "drift.json"
    argv = [str(seq), "--tracker", "truth", "--noise", "0.2", "--drift", "--json", str(out)]
    assert scale_drift.main(argv) == 0
    assert "ATE " in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["noise_px"] == 0.2 and doc["drift"] is True
    assert doc["metrics"]["ate_rmse"] < 0.05 * doc["metrics"]["path_length"]
    assert scale_drift.main([str(seq), "--tracker", "truth", "--noise", "-1"]) == 2
    assert "noise_px must be >= 0" in capsys.readouterr().err


def test_corrected_tracker_run_keeps_the_tracks_with_true_positions(tmp_path, capsys):
    from synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=15, width=240, height=180, profile="forward")
    )
    out = tmp_path / "drift.json"
    argv = [str(seq), "--tracker", "transformer", "--correct", "all", "--json", str(out)]
    assert scale_drift.main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["correct"] == "all" and doc["noise_px"] is None
    assert doc["metrics"]["ate_rmse"] < 0.05 * doc["metrics"]["path_length"]
    with pytest.raises(SystemExit) as exc:
        scale_drift.main([str(seq), "--tracker", "truth", "--correct", "all"])
    assert exc.value.code == 2 and "--correct needs" in capsys.readouterr().err
