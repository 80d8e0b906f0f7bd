"""benchmarks/track_quality_real.py: Sampson distances to ground-truth epipolar lines on a
hand-made scene, the baseline cut, short tracks and tracks.csv reading."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.track_quality_real import (
    epipolar_track_quality,
    read_tracks,
    run_track_quality,
    sampson_px,
)
from geometry.epipolar import essential_from_pose, sampson_error
from geometry.so3 import exp_so3, make_pose

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def _scene(n_frames: int = 6, n_points: int = 30, seed: int = 0):
    """Camera sliding along x (0.1 per frame, no rotation) in front of random points;
    every point seen in every frame, one track each."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n_points, 3))
    X[:, 2] = rng.uniform(4, 6, n_points)
    poses = np.stack([make_pose(np.eye(3), np.array([0.1 * f, 0.0, 0.0])) for f in range(n_frames)])
    rows = {"frame": [], "timestamp": [], "id": [], "x": [], "y": []}
    for f in range(n_frames):
        Xc = X - poses[f, :3, 3]
        for i, p in enumerate(Xc):
            rows["frame"].append(f)
            rows["timestamp"].append(0.1 * f)
            rows["id"].append(i)
            rows["x"].append(p[0] / p[2])
            rows["y"].append(p[1] / p[2])
    tracks = {k: np.array(v) for k, v in rows.items()}
    return tracks, 0.1 * np.arange(n_frames), poses


def test_exact_tracks_lie_on_their_epipolar_lines():
    tracks, ts, poses = _scene()
    q = epipolar_track_quality(tracks, ts, poses, K)
    assert q["observations"] == 30 * 5 and q["skipped_small_baseline"] == 0
    assert q["within_1px"] == 1.0 and q["median_px"] < 1e-9
    assert q["tracks"] == 30 and q["ended_tracks"] == 0 and q["short_tracks"] is None
    bands = q["by_gap"]
    assert list(bands) == ["1", "2-4", "5-9", "10-29", "30+"]
    assert [b["observations"] for b in bands.values()] == [30, 90, 30, 0, 0]
    assert bands["2-4"]["within_1px"] == 1.0 and bands["30+"]["median_px"] is None


def test_a_shift_across_the_line_is_measured_in_pixels():
    tracks, ts, poses = _scene()
    # Sideways motion: epipolar lines are the image rows. 2 px down in every later frame
    # is a Sampson distance of 2 / sqrt(2) px (both images' line gradients are equal).
    moved = (tracks["id"] == 0) & (tracks["frame"] > 0)
    tracks["y"][moved] += 2.0 / K[1, 1]
    q = epipolar_track_quality(tracks, ts, poses, K)
    assert q["within_1px"] == pytest.approx(29 / 30) and q["within_2px"] == 1.0
    # Along the line (x) nothing shows: the measure is a lower bound.
    tracks2, _, _ = _scene()
    tracks2["x"][(tracks2["id"] == 0) & (tracks2["frame"] > 0)] += 5.0 / K[0, 0]
    assert epipolar_track_quality(tracks2, ts, poses, K)["within_1px"] == 1.0


def test_sampson_px_is_the_geometry_sampson_distance():
    rng = np.random.default_rng(3)
    R, t = exp_so3(np.array([0.05, -0.1, 0.02])), np.array([0.3, -0.1, 1.0])
    E = essential_from_pose(R, t)
    n1, n2 = rng.normal(0, 0.3, (10, 2)), rng.normal(0, 0.3, (10, 2))
    expected = np.abs(sampson_error(E, n1, n2))
    np.testing.assert_allclose(sampson_px(np.repeat(E[None], 10, 0), n1, n2), expected)


def test_pairs_with_too_small_a_baseline_are_skipped():
    tracks, ts, poses = _scene()
    poses[1] = poses[0]  # the camera pauses: frame 1 has no baseline to frame 0
    poses[2:, :3, 3] += poses[1, :3, 3] - poses[2, :3, 3] + np.array([0.1, 0, 0])
    tracks["y"][tracks["frame"] == 1] += 10.0 / K[1, 1]  # would be far off, if scored
    q = epipolar_track_quality(tracks, ts, poses, K)
    assert q["skipped_small_baseline"] == 30
    assert q["observations"] == 30 * 4 and q["within_1px"] == 1.0


def test_short_tracks_are_the_ended_ones_seen_in_two_frames_or_fewer():
    tracks, ts, poses = _scene(n_frames=6, n_points=4)
    life = {0: 1, 1: 2, 2: 5, 3: 6}  # track 3 is alive in the last frame: it has not ended
    keep = np.array([f < life[i] for f, i in zip(tracks["frame"], tracks["id"], strict=True)])
    q = epipolar_track_quality({k: v[keep] for k, v in tracks.items()}, ts, poses, K)
    assert q["tracks"] == 4 and q["ended_tracks"] == 3
    assert q["short_tracks"] == pytest.approx(2 / 3)


def test_rows_of_frames_the_sequence_lacks_are_left_out():
    tracks, ts, poses = _scene()
    tracks["timestamp"][tracks["frame"] == 5] += 0.04  # between frames
    q = epipolar_track_quality(tracks, ts, poses, K)
    assert q["rows_without_frame"] == 30 and q["observations"] == 30 * 4


def test_read_tracks_and_an_empty_file(tmp_path):
    path = tmp_path / "tracks.csv"
    path.write_text(
        "frame,timestamp,id,u,v,x,y,vx,vy,age,status\n"
        "0,0.000000,7,10.0,20.0,0.1,0.2,0.0,0.0,1,new\n"
        "1,0.100000,7,11.0,20.0,0.12,0.2,1.0,0.0,2,tracked\n"
    )
    t = read_tracks(path)
    assert t["id"].tolist() == [7, 7] and t["frame"].dtype == np.int64
    np.testing.assert_allclose(t["x"], [0.1, 0.12])
    path.write_text("frame,timestamp,id,u,v,x,y,vx,vy,age,status\n")
    _, ts, poses = _scene()
    q = epipolar_track_quality(read_tracks(path), ts, poses, K)
    assert q["observations"] == 0 and q["median_px"] is None and q["tracks"] == 0
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a tracks.csv"):
        read_tracks(path)


def test_a_run_on_a_rendered_sequence(tmp_path):
    from synthetic import SyntheticConfig, render_sequence
    from vo_front import cli

    seq = render_sequence(
        tmp_path / "seq", SyntheticConfig(frames=8, width=160, height=120, profile="handheld")
    )
    out = tmp_path / "run"
    argv = [str(seq), "--tracker", "klt", "--out", str(out), "--quiet", "--no-rerun"]
    assert cli.main([*argv, "--no-plots"]) == 0
    q = run_track_quality(out, seq)
    assert q["observations"] > 100 and q["within_2px"] > 0.9
    with pytest.raises(ValueError, match="no ground truth"):
        run_track_quality(out, seq, gt_mode="ignore")
