"""Torture suite, images: bad frames through `Frontend.process` (KLT, real odometry, 160x120).

Each case checks that the front-end keeps going (a finite pose for every frame, no
exception), that the `FrameResult` says what happened (``state`` / ``message`` / ended
tracks) and that tracking is re-initialised afterwards (fresh track ids, state back to
``tracking``).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from geometry.so3 import exp_so3
from vo_front.config import FrontendConfig, TrackerConfig, VOConfig
from vo_front.frontend import Frontend
from vo_front.redetect import RedetectConfig
from vo_front.tracks import EndReason

W, H = 160, 120
STATES = {"initializing", "tracking", "stationary", "rotation", "lost"}
MOVING = ("tracking", "rotation", "stationary")  # a map exists again
RECOVER_WITHIN = 25  # frames after the bad spell by which tracking must be back


@pytest.fixture(scope="module")
def world():
    """Scene, camera path poses (90 frames, 30 Hz, forward profile) and a grey renderer."""
    from synthetic import SyntheticConfig, SyntheticScene, camera_path

    cfg = SyntheticConfig(frames=90, width=W, height=H, profile="forward", seed=3)
    scene = SyntheticScene.from_config(cfg)
    poses = camera_path(cfg).poses(np.arange(90) / cfg.fps)

    def render(pose: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(scene.render(pose)[0], cv2.COLOR_BGR2GRAY)

    return scene, poses, render


def frontend(camera, tracker: str = "klt") -> Frontend:
    frontend = FrontendConfig(redetect=RedetectConfig(target_tracks=150))
    return Frontend(camera, VOConfig(frontend=frontend, tracker=TrackerConfig(name=tracker)))


def run(fe: Frontend, images) -> list:
    return [fe.process(img, fe.frame_index / 30.0) for img in images]


def check_keeps_going(fe: Frontend, results: list) -> None:
    assert [r.index for r in results] == list(range(len(results)))
    for r in results:
        assert not r.skipped and r.state in STATES, (r.index, r.state)
        assert r.pose is not None and np.isfinite(r.pose).all(), r.index
        assert np.isfinite(r.tracks.pixels).all()
    traj = fe.trajectory()
    assert len(traj) == len(results) and np.isfinite(traj.poses).all()


def check_recovers(results: list, bad: range) -> int:
    """Tracks restart after the bad spell and the state is back; returns the recovery frame."""
    before = results[bad.start - 1]
    assert before.state in MOVING, before.state
    first_bad = results[bad.start]
    assert first_bad.state in ("lost", "initializing"), first_bad.state
    assert "lost" in first_bad.message, first_bad.message
    old_ids = before.tracks.ids
    after = results[bad.stop :]
    fresh = [r for r in after if len(r.tracks)][0]
    assert not np.isin(fresh.tracks.ids, old_ids).any()  # new ids, never reused
    back = next((r.index for r in after if r.state == "tracking"), None)
    assert back is not None and back - bad.stop < RECOVER_WITHIN, [r.state for r in after]
    assert len(results[-1].tracks) > 50
    return back


def textured(world, frames: range) -> list[np.ndarray]:
    _, poses, render = world
    return [render(poses[i]) for i in frames]


# --- constant frames ---------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 255, 128], ids=["black", "white", "grey"])
def test_constant_frames(world, value):
    scene = world[0]
    blank = [np.full((H, W), value, np.uint8)] * 3
    images = textured(world, range(14)) + blank + textured(world, range(14, 44))
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    n_before = len(results[13].tracks)
    first = results[14]
    assert len(first.tracks) == 0 and len(first.ended) == n_before  # every track ends
    assert set(first.ended.reason.tolist()) <= set(EndReason.ALL)
    for r in results[14:17]:
        assert "no texture" in r.message and len(r.tracks) == 0
        np.testing.assert_allclose(r.pose, results[13].pose)  # blind: the last pose is kept
    check_recovers(results, range(14, 17))


def test_covered_lens_for_30_frames_then_recovery(world):
    scene = world[0]
    rng = np.random.default_rng(0)
    dark = [  # a hand over the lens: dark, sensor noise only
        np.clip(6 + rng.normal(0, 1.0, (H, W)), 0, 255).astype(np.uint8) for _ in range(30)
    ]
    images = textured(world, range(14)) + dark + textured(world, range(14, 44))
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    covered = results[14:44]
    assert all(len(r.tracks) == 0 and "no texture" in r.message for r in covered)
    assert all(r.state in ("lost", "initializing") for r in covered)
    for r in covered:
        np.testing.assert_allclose(r.pose, results[13].pose)
    check_recovers(results, range(14, 44))


def test_no_keyframes_while_blind(world):
    scene = world[0]
    dark = [np.full((H, W), 6, np.uint8)] * 10
    fe = frontend(scene.camera)
    results = run(fe, textured(world, range(14)) + dark)
    assert sum(r.is_keyframe for r in results[15:]) == 0


def test_pure_noise_frames(world):
    scene = world[0]
    rng = np.random.default_rng(1)
    noise = [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(3)]
    images = textured(world, range(14)) + noise + textured(world, range(14, 44))
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    first = results[14]
    assert np.count_nonzero(first.tracks.status == "tracked") < 0.1 * len(results[13].tracks)
    for r in results[14:18]:  # noise frames and the first frame after them
        assert r.state in ("lost", "initializing"), (r.index, r.state)
    check_recovers(results, range(14, 17))


def test_sudden_cut_to_another_view(world):
    scene, poses, render = world
    far = poses[60:90].copy()  # the same room seen from the far end of the path
    yaw = np.eye(4)
    yaw[:3, :3] = exp_so3(np.array([0.0, np.pi * 0.8, 0.0]))
    cut = [render(p @ yaw) for p in far]
    images = textured(world, range(14)) + cut
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    at_cut = results[14]
    assert len(at_cut.ended) > 0.8 * len(results[13].tracks)
    assert at_cut.state in ("lost", "initializing") and "lost" in at_cut.message
    assert results[-1].state in MOVING and len(results[-1].tracks) > 50


def test_heavy_motion_blur(world):
    scene = world[0]
    kernel = np.full((1, 31), 1 / 31, np.float32)  # 31 px horizontal smear
    sharp = textured(world, range(44))
    images = sharp[:14] + [cv2.filter2D(img, -1, kernel) for img in sharp[14:18]] + sharp[18:]
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    assert results[-1].state in MOVING and len(results[-1].tracks) > 50
    # Blur changes the image, not the camera: after re-initialisation the scale is the
    # one from before the blur (the camera moves at constant speed).
    steps = np.linalg.norm(np.diff(fe.trajectory().positions, axis=0), axis=1)
    before, after = np.median(steps[1:11]), np.median(steps[30:])
    assert 0.5 < after / before < 2.0, (before, after)


def test_90_degree_roll_between_frames(world):
    scene, poses, render = world
    roll = np.eye(4)
    roll[:3, :3] = exp_so3(np.array([0.0, 0.0, np.pi / 2]))  # about the optical axis
    images = textured(world, range(14)) + [render(p @ roll) for p in poses[14:50]]
    fe = frontend(scene.camera)
    results = run(fe, images)
    check_keeps_going(fe, results)
    at_roll = results[14]
    n = len(results[13].tracks)
    assert np.count_nonzero(at_roll.tracks.status == "tracked") < 0.2 * n  # KLT cannot follow
    assert at_roll.state in ("lost", "initializing", "rotation"), at_roll.state
    assert results[-1].state == "tracking"


def test_bgr_and_odd_arrays(world):
    """Colour frames work; arrays that are no image raise the front-end's own error."""
    from vo_front.errors import VoFrontError

    scene, poses, render = world
    fe = frontend(scene.camera)
    colour = [scene.render(p)[0] for p in poses[:4]]
    results = run(fe, colour)
    assert results[-1].tracks.status.tolist().count("tracked") > 50
    for bad, match in [
        (np.zeros((H, W), np.float64), "uint8"),
        (np.zeros((H, W, 2), np.uint8), "shape"),
        (np.zeros((2, H, W, 3), np.uint8), "shape"),
        ([[0, 1], [2, 3]], "numpy"),
    ]:
        with pytest.raises(VoFrontError, match=match):
            fe.process(bad, 1.0)
    assert len(fe.process(colour[0][:, ::-1].copy(), 2.0).tracks) > 0  # still running


@pytest.mark.slow
def test_learned_tracker_on_bad_frames(world):
    """The learned tracker through black, white, noise and blur frames (its own code path)."""
    scene = world[0]
    rng = np.random.default_rng(2)
    sharp = textured(world, range(6))
    bad = [
        np.zeros((H, W), np.uint8),
        np.full((H, W), 255, np.uint8),
        rng.integers(0, 256, (H, W), dtype=np.uint8),
        cv2.blur(sharp[3], (31, 1)),
    ]
    fe = frontend(scene.camera, tracker="transformer")
    results = run(fe, sharp[:3] + bad + sharp[3:])
    check_keeps_going(fe, results)
    assert len(results[3].tracks) == 0 and "no texture" in results[3].message
    assert len(results[4].tracks) == 0
    assert len(results[-1].tracks) > 20
    assert np.count_nonzero(results[-1].tracks.status == "tracked") > 10
