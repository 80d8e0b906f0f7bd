"""Odometry on synthetic track sequences with exact ground truth."""

import dataclasses
import re

import cv2
import numpy as np
import pytest

from geometry import epipolar
from geometry.camera import PinholeCamera
from geometry.metrics import ate_rmse, estimate_alignment, path_length
from geometry.trajectory import Trajectory
from vo_front.odometry import Odometry, OdometryConfig, OdometryResult

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)


def _pose(center, yaw, pitch=0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([pitch, yaw, 0.0]))[0]
    T[:3, 3] = center
    return T


def _motion(kind: str, n: int, step: float = 0.05) -> np.ndarray:
    poses = []
    for i in range(n):
        s = i * step
        if kind == "orbit":  # sideways sway, forward drift, yaw and pitch
            c = np.array([1.5 * np.sin(s), 0.2 * np.sin(2 * s), 1.0 * s])
            poses.append(_pose(c, 0.25 * np.sin(0.7 * s), 0.05 * np.cos(s)))
        elif kind == "rotation":
            poses.append(_pose(np.zeros(3), 0.3 * np.sin(s), 0.05 * s))
        elif kind == "stationary":
            poses.append(np.eye(4))
        elif kind == "move_stop":  # translate, then stand still
            poses.append(_pose(np.array([min(i, n // 2) * step, 0.0, 0.0]), 0.0))
        elif kind == "move_rotate":  # translate, then rotate in place
            h = n // 2
            c = np.array([min(i, h) * step, 0.0, 0.0])
            poses.append(_pose(c, 0.3 * max(0, i - h) * step))
        else:
            raise ValueError(kind)
    return np.stack(poses)


def make_tracks(
    poses,
    noise_px=0.5,
    seed=0,
    n_points=1500,
    max_tracks=250,
    end_prob=0.02,
    surround=False,
    camera=CAM,
    box=((-6, -3, 3), (6, 3, 12)),
):
    """Project random landmarks; tracks end (leave image, or at random) and new ids start.

    Landmarks fill ``box`` (min and max corner) ahead of the start pose, or with
    ``surround`` a shell 4-12 units around the origin (for long turns).
    """
    rng = np.random.default_rng(seed)
    if surround:
        d = rng.normal(size=(4 * n_points, 3))
        d[:, 1] *= 0.3
        pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(4, 12, (4 * n_points, 1))
    else:
        pts = rng.uniform(*box, (n_points, 3))
    frames, track_of, next_id = [], {}, 0
    for i, T in enumerate(poses):
        cTw = np.linalg.inv(T)
        Pc = pts @ cTw[:3, :3].T + cTw[:3, 3]
        front = Pc[:, 2] > 0.5
        uv = np.full((len(pts), 2), -1e9)
        uv[front] = camera.project(Pc[front])
        vis = front & camera.in_image(uv)
        for lm in list(track_of):
            if not vis[lm] or rng.random() < end_prob:
                del track_of[lm]
        cand = np.flatnonzero(vis)
        cand = cand[~np.isin(cand, list(track_of))]
        rng.shuffle(cand)
        for lm in cand[: max(0, max_tracks - len(track_of))]:
            track_of[lm] = next_id
            next_id += 1
        lms = np.array(sorted(track_of), dtype=int)
        ids = np.array([track_of[m] for m in lms], dtype=np.int64)
        px = (uv[lms] + rng.normal(0, noise_px, (len(lms), 2))).astype(np.float32)
        frames.append((0.1 * i, ids, px, camera.undistort_points(px)))
    return frames


def run(frames, config=None, camera=CAM) -> tuple[Odometry, list[OdometryResult]]:
    odo = Odometry(camera, config)
    return odo, [odo.update(*f) for f in frames]


def gt_traj(poses) -> Trajectory:
    return Trajectory(0.1 * np.arange(len(poses)), poses)


@pytest.mark.slow
def test_synthetic_sequence_ate_and_consistent_scale():
    poses = _motion("orbit", 80)
    odo, results = run(make_tracks(poses))
    assert all(r.pose.shape == (4, 4) for r in results)
    assert results[0].state == "initializing" and np.allclose(results[0].pose, np.eye(4))
    assert {r.state for r in results[-40:]} == {"tracking"}
    assert sum(r.is_keyframe for r in results) >= 5
    est, gt = odo.trajectory(), gt_traj(poses)
    assert len(est) == len(gt)
    ate = ate_rmse(est, gt)
    assert ate < 0.01 * path_length(gt)
    # one scale along the sequence: distance covered per 10-frame chunk, est / true, after
    # the global Sim(3) scale, stays within a few percent
    s = estimate_alignment(est, gt)[0]
    d_est = np.linalg.norm(np.diff(est.positions[::10], axis=0), axis=1) * s
    d_gt = np.linalg.norm(np.diff(gt.positions[::10], axis=0), axis=1)
    ratio = d_est / d_gt
    assert np.all(np.abs(ratio - 1) < 0.04), ratio
    # landmarks are reported with ids and sensible world positions
    r = results[-1]
    assert r.landmarks.shape == (len(r.landmark_ids), 3) and len(r.landmark_ids) > 50
    assert set(r.timings_ms) >= {"essential", "pnp", "total"}


def test_outlier_tracks_are_flagged():
    poses = _motion("orbit", 40)
    frames = make_tracks(poses, seed=1)
    rng = np.random.default_rng(5)
    odo = Odometry(CAM)
    dropped: set[int] = set()
    flagged = total = 0
    prev_ids = np.zeros(0, np.int64)
    for k, (ts, ids, px, _) in enumerate(frames):
        keep = ~np.isin(ids, list(dropped))  # the front-end drops flagged tracks
        ids, px = ids[keep], px[keep].copy()
        pick = np.zeros(len(ids), bool)
        if k >= 25:  # ten tracks per frame jump 20-40 px (not new ones: nothing to check)
            old = np.flatnonzero(np.isin(ids, prev_ids))
            pick[rng.choice(old, 10, replace=False)] = True
            px[pick] += rng.uniform(20, 40, (10, 2)).astype(np.float32)
        r = odo.update(ts, ids, px, CAM.undistort_points(px))
        dropped |= set(ids[~r.inliers].tolist())
        prev_ids = ids
        if k >= 25:
            total += pick.sum()
            flagged += (~r.inliers[pick]).sum()
            assert r.inliers[~pick].mean() > 0.95  # few good tracks lost
    assert flagged / total > 0.9


def test_pure_rotation_gives_no_translation():
    poses = _motion("rotation", 30)
    odo, results = run(make_tracks(poses))
    assert "rotation" in {r.state for r in results}
    est = odo.trajectory()
    assert np.abs(est.positions).max() < 1e-9
    for Re, Rg in zip(est.rotations, poses[:, :3, :3], strict=True):
        assert np.rad2deg(np.arccos(np.clip((np.trace(Re.T @ Rg) - 1) / 2, -1, 1))) < 0.3


def test_rotation_after_translation_keeps_the_centre():
    poses = _motion("move_rotate", 60)
    odo, results = run(make_tracks(poses, seed=2))
    assert "rotation" in {r.state for r in results[35:]}
    est = odo.trajectory()
    s = estimate_alignment(est, gt_traj(poses))[0]
    centre = est.positions[35:] * s
    # the true centre is fixed for frames >= 30; the estimate moves < 2 % of the 1.5 m baseline
    assert np.linalg.norm(centre - centre[0], axis=1).max() < 0.03


def test_stationary_camera_does_not_drift():
    odo, results = run(make_tracks(_motion("stationary", 20)))
    assert {r.state for r in results[1:]} == {"stationary"}
    assert np.allclose(odo.trajectory().poses, np.eye(4))


def test_stop_after_motion_does_not_drift():
    poses = _motion("move_stop", 60)
    odo, results = run(make_tracks(poses, seed=3))
    assert "stationary" in {r.state for r in results[40:]}
    est = odo.trajectory().positions
    assert np.linalg.norm(est[40:] - est[40], axis=1).max() < 0.01 * np.linalg.norm(est[40])


def test_lost_tracking_reinitialises_and_keeps_every_frame():
    poses = _motion("orbit", 70)
    frames = make_tracks(poses, seed=4)
    empty = (np.zeros(0, np.int64), np.zeros((0, 2), np.float32), np.zeros((0, 2)))
    frames[30] = (frames[30][0], *empty)  # a black frame: every track ends
    # afterwards only new tracks (ids shifted so no id survives the gap)
    frames = frames[:31] + [(ts, ids + 10**6, px, n) for ts, ids, px, n in frames[31:]]
    odo, results = run(frames)
    assert results[30].state == "lost" and "lost" in results[30].message
    assert np.allclose(results[30].pose, results[29].pose)
    assert results[-1].state == "tracking"
    assert any("reinit" in r.message or "initialised" in r.message for r in results[31:])
    est = odo.trajectory()
    assert len(est) == 70 and np.all(np.isfinite(est.poses))
    # the trajectory stays continuous across the gap: no jump larger than a few steps
    steps = np.linalg.norm(np.diff(est.positions, axis=0), axis=1)
    assert steps[28:40].max() < 5 * np.median(steps[5:28]) + 1e-9


def test_blind_frames_make_no_keyframes_and_tracking_comes_back():
    """A covered lens (no tracks) before and after the map: "lost", no keyframe, the last pose;
    a map is initialised again once tracks are back."""
    poses = _motion("orbit", 60)
    frames = make_tracks(poses, seed=5)
    empty = (np.zeros(0, np.int64), np.zeros((0, 2), np.float32), np.zeros((0, 2)))
    blind = [*range(0, 3), *range(25, 35)]
    for i in blind:
        frames[i] = (frames[i][0], *empty)
    frames = frames[:35] + [(ts, ids + 10**6, px, n) for ts, ids, px, n in frames[35:]]
    odo, results = run(frames)
    for i in blind:
        r = results[i]
        assert r.state == "lost" and "lost" in r.message and not r.is_keyframe, (i, r.message)
    assert np.allclose(results[2].pose, np.eye(4))
    for i in range(26, 35):
        np.testing.assert_allclose(results[i].pose, results[24].pose)
    assert results[3].is_keyframe and results[3].state == "initializing"
    assert results[24].state == "tracking" and results[35].is_keyframe
    assert results[-1].state == "tracking"
    assert np.all(np.isfinite(odo.trajectory().poses))


@pytest.mark.slow
def test_long_turn_then_reinitialised_map_keeps_the_scale():
    """Translate, turn in place until every landmark is gone, translate again."""
    poses, c, yaw = [], np.zeros(3), 0.0
    for i in range(120):
        if i < 30:
            c = c + [0.05, 0, 0]
        elif i < 70:
            yaw += 0.03
        else:
            c = c + cv2.Rodrigues(np.array([0, yaw, 0.0]))[0] @ np.array([0.05, 0, 0.015])
        poses.append(_pose(c.copy(), yaw))
    poses = np.stack(poses)
    odo, results = run(make_tracks(poses, surround=True))
    states = [r.state for r in results]
    assert "rotation" in states[35:70]
    assert states[-1] == "tracking"
    lost = [i for i, s in enumerate(states) if s == "lost"]
    if lost:  # reinitialised: the message says how the new map's scale was set
        assert any("scale aligned" in r.message for r in results[lost[0] :])
    est, gt = odo.trajectory(), gt_traj(poses)
    assert ate_rmse(est, gt) < 0.03 * path_length(gt)
    # the camera centre stays put while turning
    s = estimate_alignment(est, gt)[0]
    centre = est.positions[31:69] * s
    assert np.linalg.norm(centre - centre[0], axis=1).max() < 0.05
    # step length before the turn and after the new map agree within 10 %
    step = np.linalg.norm(np.diff(est.positions, axis=0), axis=1)
    assert abs(np.median(step[100:]) / np.median(step[5:28]) - 1.0) < 0.1


def test_scene_cut_is_lost_then_reinitialised():
    poses = _motion("orbit", 70)
    frames = make_tracks(poses, seed=4)
    other = make_tracks(_motion("orbit", 70)[::-1], seed=9)
    rng = np.random.default_rng(0)
    ts, ids, px, _ = frames[40]  # the tracker follows the old ids into a new scene: garbage
    px = rng.uniform([0, 0], [640, 480], px.shape).astype(np.float32)
    frames[40] = (ts, ids, px, CAM.undistort_points(px))
    for k in range(41, 70):  # then only new tracks in the other scene
        _, ids2, px2, n2 = other[k]
        frames[k] = (frames[k][0], ids2 + 10**6, px2, n2)
    odo, results = run(frames)
    assert results[40].state == "lost"
    assert np.allclose(results[40].pose, results[39].pose)  # no jump from the garbage
    assert results[-1].state == "tracking"
    assert len(odo.trajectory()) == 70


def test_non_finite_points_are_outliers():
    poses = _motion("orbit", 40)
    frames = make_tracks(poses, seed=6)
    for k, (ts, ids, px, nrm) in enumerate(frames):
        nrm = nrm.copy()
        nrm[::25] = np.nan  # e.g. beyond the distortion model's valid radius
        frames[k] = (ts, ids, px, nrm)
    odo, results = run(frames)
    for (_, _, _, nrm), r in zip(frames, results, strict=True):
        assert not r.inliers[~np.isfinite(nrm).all(axis=1)].any()
    assert results[-1].state == "tracking"
    assert np.all(np.isfinite(odo.trajectory().poses))
    assert ate_rmse(odo.trajectory(), gt_traj(poses)) < 0.01 * path_length(gt_traj(poses))


def test_smoother_failure_is_reported_and_recovered(monkeypatch):
    from geometry.window_ba import WindowBundleAdjuster

    real_update, calls = WindowBundleAdjuster.update, {"n": 0}

    def flaky(self):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("\nIndeterminate linear system detected (simulated)")
        real_update(self)

    monkeypatch.setattr(WindowBundleAdjuster, "update", flaky)
    poses = _motion("orbit", 60)
    odo, results = run(make_tracks(poses))
    msgs = [r.message for r in results]
    assert any("smoother failed (Indeterminate linear system" in m for m in msgs)
    assert any("smoother restarted" in m for m in msgs)
    assert calls["n"] > 6  # it kept smoothing afterwards
    gt = gt_traj(poses)
    assert ate_rmse(odo.trajectory(), gt) < 0.01 * path_length(gt)


def test_short_tracks_before_initialisation_still_get_poses():
    """Slow sideways motion, 1 px noise, tracks living ~12 frames: the map may come from a later
    reference frame; it is extended backwards so the early frames get real poses."""
    poses = _motion("move_stop", 80, step=0.03)
    frames = make_tracks(poses, seed=3, noise_px=1.0, end_prob=0.08, surround=True)
    odo, results = run(frames)
    first_map = next(i for i, r in enumerate(results) if r.message.startswith("initialised"))
    assert first_map > 5
    est, gt = odo.trajectory(), gt_traj(poses)
    assert ate_rmse(est, gt) < 0.02 * path_length(gt)
    assert np.allclose(est.poses[0], np.eye(4), atol=1e-6)  # anchored at the first frame
    # the frames before the map are not left at the start: they move with the camera
    assert np.linalg.norm(est.positions[first_map - 1]) > 0.5 * np.linalg.norm(
        est.positions[first_map]
    )


def test_backward_map_extension_takes_the_ray_angle_it_is_given():
    """The initialisation window's frames before the map get landmarks from the posed frames:
    at the keyframes' least ray angle first, then at the refill's (fast motion past a far
    scene: short tracks, small ray angles)."""
    rng = np.random.default_rng(0)
    X = rng.uniform([-4, -3, 18], [4, 3, 22], (60, 3))  # ~20 units away
    poses = {0: np.eye(4), 1: _pose(np.array([0.17, 0.0, 0.0]), 0.0)}  # ~0.5 deg rays
    ids = np.arange(60, dtype=np.int64)
    known = {}
    for f, T in poses.items():
        cTw = np.linalg.inv(T)
        Pc = X @ cTw[:3, :3].T + cTw[:3, 3]
        known[f] = (ids, Pc[:, :2] / Pc[:, 2:3])
    for angle, expected in ((0.75, 0), (0.3, 60)):
        odo = Odometry(CAM)
        odo._initializer._extend_map(ids, known, poses, angle)
        assert len(odo.map.landmarks) == expected, angle
    np.testing.assert_allclose(np.stack([odo.map.landmarks[i] for i in ids]), X, rtol=1e-6)


def test_initialisation_window_tracks_without_a_landmark_keep_their_first_view():
    """After a first map too small for PnP to go on with (fewer tracked landmarks than
    ``refill_min_landmarks``), the window's tracks without a landmark have their oldest window
    frame as first view, so the map refill can triangulate them on the next frames."""
    poses = _motion("move_stop", 40, step=0.03)
    frames = make_tracks(poses, seed=3, noise_px=0.3, end_prob=0.08, surround=True)
    odo = Odometry(CAM)
    n = next(i for i, f in enumerate(frames) if odo.update(*f).message.startswith("initialised"))
    ids = frames[n][1]
    unmapped = [int(t) for t in ids if int(t) not in odo.map.landmarks]
    seen_before = [t for t in unmapped if any(t in frames[j][1] for j in range(n))]
    assert len(ids) - len(unmapped) < odo.config.refill_min_landmarks
    assert n > 3 and len(seen_before) > 10
    for t in seen_before:
        frame, uv = odo.map.first_view[t]
        first = min(j for j in range(n) if t in frames[j][1])
        assert frame < n and frame >= first  # a posed window frame, the oldest possible
        k = int(np.flatnonzero(frames[frame][1] == t)[0])
        np.testing.assert_allclose(uv, frames[frame][3][k])


def test_every_frame_of_a_long_initialisation_window_gets_a_pose():
    """Trimming the waiting window to ``init_max_frames`` keeps every frame of a long wait
    (a slice with a negative start once dropped the oldest ones, which then kept the
    rotation-only waiting pose)."""
    poses = _motion("move_stop", 90, step=0.008)  # slow: the map waits 41 frames
    frames = make_tracks(poses, seed=4, noise_px=0.1, end_prob=0.0)
    odo, results = run(frames)
    first_map = next(i for i, r in enumerate(results) if r.message.startswith("initialised"))
    assert 30 < first_map < OdometryConfig().init_max_frames
    est, gt = odo.trajectory(), gt_traj(poses)
    scale, R, t = estimate_alignment(est, gt)
    err = np.linalg.norm(scale * est.positions @ R.T + t - gt.positions, axis=1)
    waited = np.linalg.norm(gt.positions[first_map] - gt.positions[0])
    assert err[: first_map + 1].max() < 0.1 * waited, err[: first_map + 1].round(4)


def test_noisy_tracks_scale_the_thresholds():
    """2 px track noise: fixed thresholds (set for ~0.5 px tracks) drop a third of the good tracks,
    the measured noise scales them up and keeps the accuracy."""
    poses = _motion("orbit", 60)
    frames = make_tracks(poses, noise_px=2.0, seed=2)
    gt = gt_traj(poses)
    odo, results = run(frames)
    assert 1.5 < odo.noise_px < 3.5
    assert np.mean([r.inliers.mean() for r in results[10:]]) > 0.95
    assert ate_rmse(odo.trajectory(), gt) < 0.01 * path_length(gt)
    fixed, results_fixed = run(frames, OdometryConfig(adaptive_thresholds=False))
    assert np.mean([r.inliers.mean() for r in results_fixed[10:]]) < 0.9


def test_bad_input_raises_value_error():
    odo = Odometry(CAM)
    with pytest.raises(ValueError, match="track_ids"):
        odo.update(0.0, np.zeros((3, 2), np.int64), np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="pixels must have shape"):
        odo.update(0.0, np.arange(3), np.zeros((4, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="unique"):
        odo.update(0.0, np.array([1, 1, 2]), np.zeros((3, 2)), np.zeros((3, 2)))
    # an empty first frame is fine
    r = odo.update(0.0, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    assert r.inliers.shape == (0,)


def test_config_defaults_and_validation():
    cfg = OdometryConfig()
    assert cfg.ransac_threshold_px > 0 and cfg.min_tracks >= 5
    with pytest.raises(ValueError, match="ransac_threshold_px"):
        OdometryConfig(ransac_threshold_px=0)
    with pytest.raises(ValueError, match="min_pnp_points"):
        OdometryConfig(min_pnp_points=3)
    with pytest.raises(ValueError, match="init_multiview_margin"):
        OdometryConfig(init_multiview_margin=1.5)
    with pytest.raises(ValueError, match="camera must be"):
        Odometry(object())


def test_smoother_settings_reach_the_smoother():
    """The smoother section is Odometry's third argument (None: the defaults)."""
    from geometry.smoother import KeyframeSmoother, SmootherConfig
    from geometry.window_ba import WindowBundleAdjuster

    assert Odometry(CAM).smoother_config == SmootherConfig()
    frames = make_tracks(_motion("orbit", 30))
    for backend, kind in (("window", WindowBundleAdjuster), ("batch", KeyframeSmoother)):
        odo = Odometry(CAM, OdometryConfig(), SmootherConfig(backend=backend))
        results = [odo.update(*f) for f in frames]
        assert results[-1].state == "tracking" and isinstance(odo._smoother, kind), backend


def _klt_run(path, target=512):
    """KLT tracks (the team's tracker through its registry) fed to the odometry."""
    from tracker.registry import create_tracker
    from vo_front.sequences import open_sequence

    seq = open_sequence(path)
    cam, trk = seq.camera, create_tracker("klt")
    odo = Odometry(cam)
    prev, pts, ids, nid = None, np.zeros((0, 2), np.float32), np.zeros(0, np.int64), 0
    for frame in seq:
        feat = trk.prepare(frame.image)
        if prev is not None and len(pts):
            out = trk.track(prev, pts, feat)
            ok = out.status == 0
            pts, ids = out.points[ok], ids[ok]
        if len(pts) < target:
            mask = np.full(feat.shape, 255, np.uint8)
            for p in pts:
                cv2.circle(mask, (int(p[0]), int(p[1])), 10, 0, -1)
            det = trk.detect(feat, target - len(pts), mask=mask, min_distance=10)
            pts = np.concatenate([pts, det.points]).astype(np.float32)
            ids = np.concatenate([ids, np.arange(nid, nid + len(det.points))])
            nid += len(det.points)
        r = odo.update(frame.timestamp, ids, pts, cam.undistort_points(pts))
        pts, ids = pts[r.inliers], ids[r.inliers]
        prev = feat
    return odo.trajectory(), seq.ground_truth


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, bound_m",
    [("tum_fr2_desk_20", 0.007), ("kitti00_0100_0119", 0.02)],
)
def test_real_sequences_with_klt(name, bound_m):
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "sequences" / name
    if not path.exists():
        pytest.skip(f"{path} not present (shared real data)")
    est, gt = _klt_run(path)
    assert len(est) == len(gt) and np.all(np.isfinite(est.poses))
    assert ate_rmse(est, gt) < bound_m


def _stationary_then_moving(n_still: int, n_move: int, kept_from_first: int = 40):
    """Camera still for ``n_still`` frames, then sideways; all but ``kept_from_first`` tracks of
    frame 0 are replaced from frame 1 on, so the first keyframe shares too few tracks to be the
    initialisation reference and the oldest frame of the waiting window is chosen instead."""
    x = 0.15 * np.maximum(0, np.arange(n_still + n_move) - n_still)
    poses = np.stack([_pose(np.array([xi, 0.0, 0.0]), 0.0) for xi in x])
    frames = make_tracks(poses, seed=6, end_prob=0.0)
    replaced = frames[0][1][kept_from_first:]
    out = frames[:1]
    for ts, ids, px, n in frames[1:]:
        out.append((ts, np.where(np.isin(ids, replaced), ids + 10**6, ids), px, n))
    return poses, out


def test_full_initialisation_window_keeps_its_reference_frame():
    """With the waiting window full, the reference chosen for a frame stays in the window
    (its oldest frame once was, and the frame's own append pushed it out: a KeyError)."""
    cfg = OdometryConfig(init_max_frames=5)
    poses, frames = _stationary_then_moving(12, 14)
    odo, results = run(frames, cfg)
    assert all(r.state == "stationary" for r in results[2:12]), [r.message for r in results]
    first_map = next(i for i, r in enumerate(results) if r.message.startswith("initialised"))
    assert first_map > 12 and results[-1].state == "tracking"
    assert not any("internal error" in r.message for r in results)
    est, gt = odo.trajectory(), gt_traj(poses)
    assert len(est) == len(frames) and np.all(np.isfinite(est.poses))
    sl = slice(first_map - cfg.init_max_frames + 1, len(frames))
    assert ate_rmse(est[sl], gt[sl]) < 0.05 * path_length(gt)


def test_internal_error_resets_to_lost_instead_of_raising(monkeypatch):
    """Last line of defence: an internal KeyError/IndexError never escapes update(); the frame
    is "lost" with a message, keeps the last pose, and the odometry initialises again."""
    poses = _motion("orbit", 50)
    frames = make_tracks(poses, seed=7)
    odo = Odometry(CAM)
    results = [odo.update(*f) for f in frames[:20]]
    assert results[-1].state == "tracking"
    original = Odometry._track

    before = odo.trajectory().poses

    def broken(self, index, timestamp, ids, nrm, inliers, timings):
        self.map.add_frame(timestamp, np.eye(4), None)  # leaves a half-made frame behind
        self.map.new_keyframe(index - 5, np.eye(4), ids, nrm)  # and a keyframe of an older frame
        raise KeyError(12345)

    monkeypatch.setattr(Odometry, "_track", broken)
    r = odo.update(*frames[20])
    assert r.state == "lost" and "internal error" in r.message and "KeyError" in r.message
    np.testing.assert_allclose(r.pose, results[-1].pose)
    monkeypatch.setattr(Odometry, "_track", original)
    results += [r] + [odo.update(*f) for f in frames[21:]]
    assert results[-1].state == "tracking"
    assert any(x.message.startswith("initialised") for x in results[21:])
    est = odo.trajectory()
    assert len(est) == 50 and np.all(np.isfinite(est.poses))
    np.testing.assert_allclose(est.poses[15], before[15], atol=0.05)  # untouched by the reset


@pytest.mark.parametrize("refill", [0, 40])
def test_map_refill_keeps_tracking_when_the_landmarks_run_out(refill):
    """A fast pan can outrun keyframe triangulation: with the map gone but the tracks fine,
    the tracks' first views re-seed it (same scale) instead of a loss and a new map."""
    poses = _motion("orbit", 60)
    frames = make_tracks(poses, seed=2)
    odo = Odometry(CAM, OdometryConfig(refill_min_landmarks=refill))
    results = [odo.update(*f) for f in frames[:50]]
    assert results[-1].state == "tracking"
    odo.map.landmarks.clear()  # the map ran out
    results += [odo.update(*f) for f in frames[50:]]
    states = [r.state for r in results[50:]]
    if refill == 0:
        assert states[0] == "lost"
        return
    assert set(states) == {"tracking"}, states
    # the scale carries over: est / true step length after the refill as before it
    step = np.linalg.norm(np.diff(odo.trajectory().positions, axis=0), axis=1)
    ratio = step / np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert abs(np.median(ratio[50:]) / np.median(ratio[40:49]) - 1.0) < 0.1


@pytest.mark.parametrize("coast", [True, False])
def test_fallback_coasts_at_the_last_velocity(coast):
    """PnP without a map while panning and walking: the rotation fallback moves the centre
    on at the steady velocity of the last frames (off: it stays at the keyframe's)."""
    poses = np.stack([_pose(np.array([0.04 * i, 0.0, 0.0]), 0.012 * i) for i in range(42)])
    frames = make_tracks(poses, seed=2, surround=True)
    odo = Odometry(CAM, OdometryConfig(fallback_velocity=coast))
    results = [odo.update(*f) for f in frames[:40]]
    assert results[-1].state == "tracking"
    odo.map.landmarks.clear()  # the map and the tracks' first views are gone: PnP must fail
    odo.map.first_view.clear()
    fallback = odo.update(*frames[40])
    assert fallback.state == "rotation"
    c = odo.trajectory().positions[35:40]  # their best (smoothed) poses, as the coasting uses
    step = (c[-1] - c[0]) / 4
    miss = np.linalg.norm(fallback.pose[:3, 3] - (c[-1] + step)) / np.linalg.norm(step)
    if coast:
        assert "last velocity" in fallback.message
        assert miss < 0.05  # one more step, the same as the last ones
    else:
        assert "keyframe centre" in fallback.message
        assert miss > 0.9  # held at a past keyframe's centre


@pytest.mark.parametrize("parallax", [0.75, 0.3])
def test_refill_parallax_sets_how_short_a_baseline_reseeds_the_map(parallax):
    """A far scene and tracks only 3 frames old when the map runs out: a 0.3 deg refill
    re-seeds the map from that short baseline, the 0.75 deg keyframe angle barely does."""
    poses = np.stack([_pose(np.array([0.03 * i, 0.0, 0.0]), 0.01 * i) for i in range(46)])
    frames = make_tracks(poses, seed=2, surround=True)
    odo = Odometry(CAM, OdometryConfig(refill_parallax_deg=parallax))
    for f in frames[:40]:
        odo.update(*f)
    _, ids, _, nrm = frames[37]
    odo.map.landmarks.clear()  # the map ran out; every track was first seen 3 frames ago
    odo.map.first_view = {int(t): (37, n.copy()) for t, n in zip(ids, nrm, strict=True)}
    first = odo.update(*frames[40])
    if parallax < 0.5:
        assert first.state == "tracking"
        assert int(re.search(r"(\d+) PnP inliers", first.message).group(1)) > 150
    elif first.state == "tracking":  # a few landmarks at most: PnP at its minimum, or lost
        assert int(re.search(r"(\d+) PnP inliers", first.message).group(1)) < 50
    else:
        assert first.state == "lost"


def _angle(u: np.ndarray, v: np.ndarray) -> float:
    c = abs(float(u @ v)) / (np.linalg.norm(u) * np.linalg.norm(v))
    return float(np.degrees(np.arccos(min(c, 1.0))))


@pytest.mark.parametrize("multiview", [False, True])
def test_first_map_is_the_one_the_window_fits(monkeypatch, multiview):
    """A wrong two-view pose ranked first (scoring about as well as the truth) makes a wrong
    first map unless the other candidates' maps are checked against the whole window
    (``init_multiview_ratio``)."""
    real = epipolar.relative_pose_candidates
    injected = []

    def wrong_first(rel, n1, n2, thr, *args, **kwargs):
        cands = real(rel, n1, n2, thr, *args, **kwargs)
        if not cands:
            return cands
        best = min(cands, key=lambda c: c.cost)
        # a local minimum of the two-view cost, its translation far from the best pose's
        rot = epipolar.fit_rotation(n1, n2).R
        minima = real(best.pose, n1, n2, thr, rotation=rot, keep=40)[1:]
        far = [c for c in minima if _angle(c.pose.t, best.pose.t) > 20 and c.cost < 4 * best.cost]
        if not far:
            return cands
        wrong = min(far, key=lambda c: c.cost)
        injected.append(wrong)
        ranked_first = epipolar.PoseCandidate("ransac", wrong.pose, 0.9 * best.cost)
        ransac = epipolar.PoseCandidate("RANSAC's pose", cands[0].pose, cands[0].cost)
        return [ranked_first, *cands[1:], ransac]

    monkeypatch.setattr(epipolar, "relative_pose_candidates", wrong_first)
    camera = PinholeCamera(640, 480, 800.0, 800.0, 319.5, 239.5)
    poses = _motion("orbit", 20, step=0.04)
    frames = make_tracks(poses, noise_px=0.2, camera=camera, box=((-4, -3, 10), (4, 3, 11)))
    # no window bundle adjustment (it would mend this map too) and a low ray-angle gate (this
    # wrong pose has smaller ray angles than the truth, the real ones had larger)
    cfg = OdometryConfig(
        init_multiview_ratio=1.5 if multiview else 0.0,
        init_bundle_adjust=False,
        init_min_parallax_deg=0.3,
    )
    _, results = run(frames, cfg, camera)
    k = next(i for i, r in enumerate(results) if r.state == "tracking")
    assert injected  # the first map's frame had a wrong pose ranked first
    moved = results[k].pose[:3, 3] - results[0].pose[:3, 3]
    error = _angle(moved, poses[k][:3, 3] - poses[0][:3, 3])
    if multiview:
        assert "window fit" in results[k].message and error < 3.0
    else:
        assert error > 30.0


def _map_residual_px(odo) -> float:
    """Median reprojection error (px) of every kept keyframe observation of a landmark,
    ended tracks' included."""
    whole = dataclasses.replace(odo.map, landmarks={**odo.map.archive, **odo.map.landmarks})
    errors = [
        whole.reprojection_errors(kf.pose, kf.ids, kf.normalized)[1]
        for kf in odo.map.keyframes.values()
    ]
    return float(np.median(np.concatenate(errors)) * odo.focal)


def test_finish_bundle_adjusts_the_whole_map_with_ended_tracks_landmarks():
    poses = _motion("orbit", 120)
    frames = make_tracks(poses, noise_px=1.0, end_prob=0.08, seed=3)
    odo, results = run(frames)
    gt = gt_traj(poses)
    before, residual = odo.trajectory(), _map_residual_px(odo)
    note = odo.finish()
    m = re.fullmatch(r"final bundle adjustment: (\d+) keyframes, (\d+) landmarks, \d+ ms", note)
    assert m, note
    assert int(m.group(1)) == len(odo.map.keyframes)
    # the tracks end young, so most landmarks it adjusts belong to ended tracks
    assert int(m.group(2)) > 3 * len(results[-1].landmark_ids)
    # the keyframes moved, the map still fits its observations (the residual is the noise's),
    # and the run is not broken: whether it helps the ATE is the VO benchmark's to judge
    moved = np.linalg.norm(odo.trajectory().positions - before.positions, axis=1)
    assert moved.max() > 1e-4
    assert _map_residual_px(odo) < 1.01 * residual
    assert ate_rmse(odo.trajectory(), gt) < 1.2 * ate_rmse(before, gt)

    from geometry.smoother import SmootherConfig

    odo0 = Odometry(CAM, smoother=SmootherConfig(final_iterations=0))
    for f in frames:
        odo0.update(*f)
    kept = odo0.trajectory()
    assert odo0.finish() == ""
    np.testing.assert_array_equal(odo0.trajectory().poses, kept.poses)
    np.testing.assert_array_equal(kept.poses, before.poses)


@pytest.mark.parametrize("refine", [True, False])
def test_finish_refits_a_focal_length_that_is_off(refine):
    """Tracks of a camera with f = 500 px, run as if it had 525: with final_refine_focal the
    final adjustment finds the focal length the tracks were made with, and the trajectory
    comes nearer the truth; without it the focal length stays."""
    from geometry.smoother import SmootherConfig

    poses = _motion("orbit", 120)
    wrong = PinholeCamera(640, 480, 525.0, 525.0, 319.5, 239.5)
    frames = [
        (t, ids, px, wrong.undistort_points(px))
        for t, ids, px, _ in make_tracks(poses, noise_px=0.5, end_prob=0.05, seed=4)
    ]
    odo = Odometry(wrong, smoother=SmootherConfig(final_refine_focal=refine))
    for f in frames:
        odo.update(*f)
    online = odo.trajectory()
    note = odo.finish()
    error = ate_rmse(odo.trajectory(), gt_traj(poses))
    if not refine:
        assert "focal" not in note and odo.focal_refined is None
        return
    assert re.search(r"focal length refined 525.0 -> \d+.\d px \(-\d.\d %, \d+ sigma\)", note)
    assert odo.focal_refined == pytest.approx(500.0, rel=0.01)
    assert error < 0.8 * ate_rmse(online, gt_traj(poses))


def test_finish_keeps_a_focal_length_that_is_right():
    from geometry.smoother import SmootherConfig

    poses = _motion("orbit", 120)
    odo = Odometry(CAM, smoother=SmootherConfig(final_refine_focal=True))
    for f in make_tracks(poses, noise_px=0.5, end_prob=0.05, seed=4):
        odo.update(*f)
    note = odo.finish()
    assert re.search(
        r"focal length kept: the fit 500.0 -> \d+.\d px \([+-]\d.\d %, \d.\d sigma", note
    )
    assert odo.focal_refined is None


def test_the_archive_keeps_only_landmarks_a_kept_keyframe_saw():
    from vo_front.odometry_base import MapState

    state = MapState(keep_observations=5)
    for i in range(40):
        state.add_frame(float(i), np.eye(4), None)
        ids = np.arange(10 * i, 10 * i + 10)
        state.new_keyframe(i, np.eye(4), ids, np.zeros((10, 2)))
        state.archive.update({int(t): np.zeros(3) for t in ids})
    # pruned at keyframe 30 to what keyframes 25-30 saw; keyframes 31-39 added theirs since
    assert set(state.archive) == set(range(250, 400))
    state.forget_map()
    assert state.archive == {}
