"""RerunLogger writes a readable .rrd with the entities it documents."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from geometry.camera import PinholeCamera
from vo_front.frontend import FrameResult, Tracks
from vo_front.rerun_log import RerunLogger
from vo_front.tracks import EndedTracks

rr = pytest.importorskip("rerun")


def _result(i: int, *, skipped: bool = False, keyframe: bool = False) -> FrameResult:
    rng = np.random.default_rng(i)
    n = 20
    pose = np.eye(4)
    pose[:3, 3] = [0.05 * i, 0.0, 0.01 * i]
    status = np.array(["tracked"] * 15 + ["new"] * 5)
    return FrameResult(
        index=i,
        timestamp=0.1 * i,
        tracks=Tracks(
            ids=np.arange(n, dtype=np.int64) + i,
            pixels=rng.uniform(0, 60, (n, 2)).astype(np.float32),
            normalized=rng.normal(0, 0.3, (n, 2)),
            velocity=np.zeros((n, 2), np.float32),
            age=np.ones(n, np.int32),
            status=status,
            confidence=np.ones(n, np.float32),
        ),
        ended=EndedTracks(
            ids=np.array([100, 101], np.int64),
            pixels=np.array([[5, 5], [9, 9]], np.float32),
            age=np.array([3, 4], np.int32),
            reason=np.array(["occluded", "outlier"]),
        ),
        pose=None if skipped else pose,
        is_keyframe=keyframe,
        landmark_ids=np.arange(4, dtype=np.int64),
        landmarks=rng.normal(0, 1, (4, 3)),
        state="skipped" if skipped else "tracking",
        message="frame skipped" if skipped else "",
        timings_ms={"prepare": 1.0, "track": 2.0, "total": 3.0},
        num_inliers=15,
        skipped=skipped,
        image=None if skipped else rng.integers(0, 255, (48, 64)).astype(np.uint8),
        tails=[rng.uniform(0, 60, (3, 2)).astype(np.float32) for _ in range(n)],
    )


def _entities(path) -> set[str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer" for files of a run that died
        chunks = rr.chunk.RrdReader(path).stream().to_chunks()
    return {c.entity_path for c in chunks}


def test_rrd_contains_logged_entities(tmp_path, monkeypatch):
    monkeypatch.setenv("CI", "true")
    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    path = tmp_path / "run.rrd"
    log = RerunLogger(path, cam)
    for i in range(6):
        gt = np.eye(4)
        gt[:3, 3] = [0.1 * i, 0.0, 0.02 * i]
        log.on_frame(_result(i, keyframe=i % 2 == 0, skipped=i == 4), gt_pose=gt)
    log.close()
    log.close()  # idempotent
    ents = _entities(path)
    for e in (
        "/world",
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/tracks",
        "/world/camera/image/ended",
        "/world/camera/image/tails",
        "/world/trajectory/00000",
        "/world/keyframes/00000",
        "/world/landmarks",
        "/world/ground_truth",
        "/metrics/tracks",
        "/metrics/inlier_ratio",
        "/timings/track",
        "/log",
    ):
        assert e in ents, f"{e} missing from {sorted(ents)}"
    # Frames were logged on the "frame" timeline.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = rr.chunk.RrdReader(path).stream().to_chunks()
    timelines = {t for c in chunks if c.entity_path == "/metrics/tracks" for t in c.timeline_names}
    assert {"frame", "time"} <= timelines


def test_rrd_readable_without_close(tmp_path):
    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    path = tmp_path / "partial.rrd"
    log = RerunLogger(path, cam)
    for i in range(3):
        log.on_frame(_result(i))
    log.rec.flush()  # what happens every flush_every frames; no footer written
    assert "/world/camera/image/tracks" in _entities(path)
    log.close()


def test_trajectory_is_logged_in_bounded_blocks(tmp_path):
    from vo_front.rerun_log import RerunConfig

    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    path = tmp_path / "blocks.rrd"
    log = RerunLogger(path, cam, RerunConfig(trajectory_block=3, log_image=False))
    for i in range(7):
        log.on_frame(_result(i))
    log.close()
    ents = _entities(path)
    assert {"/world/trajectory/00000", "/world/trajectory/00001", "/world/trajectory/00002"} <= ents
    assert "/world/trajectory/00003" not in ents
    # Blocks join up: each starts with the previous block's last camera centre.
    assert len(log._traj.points) == 3  # block 2 holds frames 4, 5, 6
    np.testing.assert_allclose(log._traj.points[0], [0.2, 0.0, 0.04])


def test_pad_tails_keeps_the_drawn_line():
    from vo_front.rerun_log import _pad_tails

    tails = [
        np.array([[0, 0], [1, 1], [2, 2]], np.float32),
        np.array([[5, 5]], np.float32),
        np.array([[7, 7], [8, 9]], np.float32),
    ]
    out = _pad_tails(tails, length=2)
    assert out.shape == (2, 2, 2)  # single-point tails dropped, tails cut to 2 points
    np.testing.assert_array_equal(out[0], [[1, 1], [2, 2]])
    out = _pad_tails(tails, length=8)
    np.testing.assert_array_equal(out[1], [[7, 7], [7, 7], [8, 9]])  # padded with its start
    assert _pad_tails([], 8).shape == (0, 2, 2)


def test_image_is_jpeg_compressed(tmp_path):
    cam = PinholeCamera(320, 240, 200.0, 200.0, 159.5, 119.5)
    res = _result(0)
    rng = np.random.default_rng(0)
    res.image = (rng.integers(0, 8, (240, 320)) + 100).astype(np.uint8)
    path = tmp_path / "img.rrd"
    log = RerunLogger(path, cam)
    for i in range(5):
        res.index = i
        log.on_frame(res)
    log.close()
    # 5 raw frames would be 5 * 76.8 kB; JPEG keeps them far smaller.
    assert path.stat().st_size < 5 * 320 * 240 * 0.6
