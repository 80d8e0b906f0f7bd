"""vo_front.plots: the run's figures, and figures left out with a note where they can't be drawn."""

from __future__ import annotations

import json

import numpy as np
import pytest

from geometry.so3 import make_pose
from vo_front import cli
from vo_front.plots import PlotWriter, plane_axes

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("plots") / "seq"
    cfg = SyntheticConfig(frames=12, width=200, height=150, profile="forward", seed=2)
    return render_sequence(out, cfg)


def test_a_run_draws_both_figures(sequence, tmp_path):
    out = tmp_path / "run"
    assert cli.main([str(sequence), "--tracker", "klt", "--out", str(out), "--quiet"]) == 0
    for name in ("trajectory.png", "errors.png"):
        assert (out / name).read_bytes()[:8] == PNG, name
    none = tmp_path / "none"
    argv = [str(sequence), "--tracker", "klt", "--out", str(none), "--quiet", "--no-plots"]
    assert cli.main(argv + ["--no-rerun"]) == 0
    assert not (none / "trajectory.png").exists() and (none / "metrics.json").exists()


def test_without_ground_truth_the_error_curve_is_left_out(sequence, tmp_path, capsys):
    out = tmp_path / "run"
    argv = [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet", "--no-rerun"]
    assert cli.main(argv + ["--gt-mode", "ignore"]) == 0
    assert (out / "trajectory.png").read_bytes()[:8] == PNG
    assert (out / "errors.png").read_bytes()[:8] == PNG  # the track counts still
    assert "no error curve (no ground truth" in capsys.readouterr().err


def test_one_frame_leaves_both_out_and_every_other_output(sequence, tmp_path, capsys):
    out = tmp_path / "run"
    argv = [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet", "--no-rerun"]
    assert cli.main(argv + ["--max-frames", "1"]) == 0
    err = capsys.readouterr().err
    assert "trajectory.png left out: fewer than two posed frames" in err
    assert "errors.png left out: fewer than two processed frames" in err
    assert not (out / "trajectory.png").exists() and not (out / "errors.png").exists()
    assert json.loads((out / "metrics.json").read_text())["frames"] == 1


def test_plane_axes_is_a_top_view_in_any_world_frame():
    """A path on the ground plane: y up in one world, z up in another; both views are the
    ground plane."""
    t = np.linspace(0, 1, 50)
    ground = np.stack([np.cos(3 * t), 0.01 * np.sin(40 * t), 2 * np.sin(3 * t)], 1)
    for positions, up in ((ground, 1), (ground[:, [0, 2, 1]], 2)):
        axes = plane_axes(positions)
        assert abs(axes[:, up]).max() < 0.05


def test_an_unwritable_folder_is_a_note(tmp_path):
    writer = PlotWriter(tmp_path / "gone")
    from vo_front.frontend import FrameResult, Tracks
    from vo_front.tracks import EndedTracks

    for i in range(3):
        tracks = Tracks(
            ids=np.zeros(0, np.int64),
            pixels=np.zeros((0, 2), np.float32),
            normalized=np.zeros((0, 2)),
            velocity=np.zeros((0, 2), np.float32),
            age=np.zeros(0, np.int32),
            status=np.zeros(0, str),
            confidence=np.zeros(0, np.float32),
        )
        pose = make_pose(np.eye(3), np.array([0.1 * i, 0.0, 0.02 * i * i]))
        result = FrameResult(
            index=i,
            timestamp=0.1 * i,
            tracks=tracks,
            ended=EndedTracks.empty(),
            pose=pose,
            is_keyframe=False,
            landmark_ids=np.zeros(0, np.int64),
            landmarks=np.zeros((0, 3)),
            state="tracking",
            message="",
            timings_ms={},
        )
        writer.on_frame(result, pose)
    writer.close()
    assert len(writer.notes) == 2 and all("not written" in n for n in writer.notes)
