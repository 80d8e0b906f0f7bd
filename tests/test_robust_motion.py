"""Torture suite, motion: rendered camera motions that break naive VO (KLT, real odometry).

- a stationary camera (sensor noise only) must not drift;
- a pure rotation must not invent a translation;
- very fast motion loses tracking, which must come back.

Frames are rendered in memory from one scene (160x120, one 320x240 view of the same room),
with the renderer's sensor noise, and fed straight to `Frontend.process`.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from geometry.so3 import exp_so3, log_so3
from vo_front.config import FrontendConfig, TrackerConfig, VOConfig
from vo_front.frontend import Frontend
from vo_front.redetect import RedetectConfig

FPS = 30.0


@pytest.fixture(scope="module")
def scene():
    from synthetic import SyntheticConfig, SyntheticScene

    return SyntheticScene.from_config(SyntheticConfig(width=160, height=120, seed=3))


def path(profile: str, frames: int) -> np.ndarray:
    from synthetic import SyntheticConfig, camera_path

    cfg = SyntheticConfig(frames=frames, width=160, height=120, profile=profile, seed=3)
    return camera_path(cfg).poses(np.arange(frames) / FPS)


def noisy(bgr: np.ndarray, i: int) -> np.ndarray:
    """Grey frame with the renderer's sensor noise (sigma 1 grey level, seeded by i)."""
    from synthetic.photometric import apply_photometric

    out = apply_photometric(bgr, 1.0, 1.0, np.random.default_rng(i))
    return cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)


def grey(scene, pose: np.ndarray, i: int) -> np.ndarray:
    return noisy(scene.render(pose)[0], i)


def run(scene, poses, images=None, target: int = 150) -> tuple[Frontend, list]:
    frontend = FrontendConfig(redetect=RedetectConfig(target_tracks=target))
    cfg = VOConfig(frontend=frontend, tracker=TrackerConfig(name="klt"))
    fe = Frontend(scene.camera, cfg)
    results = []
    for i, pose in enumerate(poses):
        img = images[i] if images is not None else grey(scene, pose, i)
        results.append(fe.process(img, i / FPS))
    assert all(r.pose is not None and np.isfinite(r.pose).all() for r in results)
    assert len(fe.trajectory()) == len(poses)
    return fe, results


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.rad2deg(np.linalg.norm(log_so3(Ra.T @ Rb))))


def yawed(pose: np.ndarray, deg: float) -> np.ndarray:
    out = pose.copy()
    out[:3, :3] = pose[:3, :3] @ exp_so3(np.array([0.0, np.deg2rad(deg), 0.0]))
    return out


# --- stationary --------------------------------------------------------------------------
def test_stationary_from_the_start_does_not_move(scene):
    pose = path("forward", 1)[0]
    clean = scene.render(pose)[0]
    images = [noisy(clean, i) for i in range(100)]
    fe, results = run(scene, [pose] * 100, images)
    traj = fe.trajectory()
    assert np.abs(traj.positions).max() < 1e-6  # no map, no scale: the camera stays put
    assert max(angle_deg(traj.rotations[0], R) for R in traj.rotations) < 0.05
    assert results[-1].state in ("initializing", "stationary")
    assert len(results[-1].tracks) > 80  # tracks survive 100 frames of noise


def test_stationary_after_motion_200_frames_no_drift(scene):
    moving = path("forward", 31)
    poses = list(moving) + [moving[-1]] * 169  # 1 s of motion, then still for 5.6 s
    clean = {}

    def render(k: int) -> np.ndarray:
        if k not in clean:
            clean[k] = scene.render(poses[k])[0]
        return clean[k]

    images = [noisy(render(min(i, 30)), i) for i in range(200)]
    fe, results = run(scene, poses, images)
    traj = fe.trajectory()
    moved = np.linalg.norm(traj.positions[30] - traj.positions[0])
    assert moved > 0
    drift = np.linalg.norm(traj.positions[30:] - traj.positions[30], axis=1).max()
    assert drift < 0.005 * moved, (drift, moved)  # measured 0.03 % of the distance moved
    assert max(angle_deg(traj.rotations[30], R) for R in traj.rotations[30:]) < 0.2
    still = [r.state for r in results[50:]]
    assert still.count("stationary") > 0.8 * len(still)
    assert len(results[-1].tracks) > 80


# --- pure rotation -----------------------------------------------------------------------
def test_pure_rotation_invents_no_translation(scene):
    from synthetic import SyntheticScene, make_camera

    big = SyntheticScene(scene.planes, make_camera(320, 240), scene.boxes)  # same room
    poses = path("rotation", 100)
    assert np.ptp(poses[:, :3, 3], axis=0).max() == 0  # the camera centre is fixed
    fe, results = run(big, poses, target=300)
    traj = fe.trajectory()
    assert np.abs(traj.positions).max() < 1e-3
    turned = angle_deg(poses[0][:3, :3], poses[-1][:3, :3])
    assert turned > 10
    assert abs(angle_deg(traj.rotations[0], traj.rotations[-1]) - turned) < 0.1 * turned
    assert all(r.state != "lost" for r in results)


def test_pure_rotation_low_resolution_invents_no_translation(scene):
    poses = path("rotation", 120)
    fe, _ = run(scene, poses)
    assert np.abs(fe.trajectory().positions).max() < 1e-3


def test_rotation_in_place_after_moving(scene):
    moving = path("forward", 31)
    poses = list(moving) + [yawed(moving[-1], 1.0 * k) for k in range(1, 60)]  # 59 deg turn
    fe, results = run(scene, poses)
    traj = fe.trajectory()
    moved = np.linalg.norm(traj.positions[30] - traj.positions[0])
    invented = np.linalg.norm(traj.positions[30:] - traj.positions[30], axis=1).max()
    assert invented < 0.1 * moved, (invented, moved)  # measured 6.4 % at 160x120
    turned = angle_deg(traj.rotations[30], traj.rotations[-1])
    assert abs(turned - 59.0) < 3.0, turned
    assert "rotation" in {r.state for r in results[31:]}


# --- very fast motion --------------------------------------------------------------------
def test_very_fast_motion_loses_tracking_then_recovers(scene):
    base = path("forward", 120)
    poses = list(base[:15])
    k, yaw = 14, 0.0
    for _ in range(4):  # a whip pan: 6 path frames and 20 degrees of yaw per frame
        k, yaw = k + 6, yaw + 20.0
        poses.append(yawed(base[k], yaw))
    for _ in range(40):
        k += 1
        poses.append(yawed(base[k], yaw))
    fe, results = run(scene, poses)
    assert results[14].state in ("tracking", "rotation", "stationary")
    fast = results[15:19]
    lost = [r for r in fast if r.state == "lost"]
    assert lost and "tracking lost" in lost[0].message
    assert all(np.count_nonzero(r.tracks.status == "tracked") < 0.3 * 100 for r in fast[:1])
    back = next(r.index for r in results[19:] if r.state == "tracking")
    assert back - 19 < 20, back
    assert results[-1].state in ("tracking", "rotation") and len(results[-1].tracks) > 80
    assert results[-1].num_inliers > 40
