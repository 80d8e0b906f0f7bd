"""The smoothers (sliding-window bundle adjustment, gtsam fixed-lag smoother) on synthetic
keyframes and landmarks."""

import numpy as np
import pytest

from geometry.smoother import KeyframeSmoother, SmootherConfig, make_smoother
from geometry.window_ba import WindowBundleAdjuster

F = 500.0


def scene(n_kf=12, n_pts=300, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-4, -3, 5], [4, 3, 12], (n_pts, 3))
    poses = []
    for k in range(n_kf):
        T = np.eye(4)
        T[:3, 3] = [0.3 * k, 0.05 * np.sin(k), 0.1 * k]
        poses.append(T)
    return rng, pts, poses


def observe(rng, pts, T, noise_px=0.5):
    cTw = np.linalg.inv(T)
    Pc = pts @ cTw[:3, :3].T + cTw[:3, 3]
    return Pc[:, :2] / Pc[:, 2:] + rng.normal(0, noise_px / F, (len(pts), 2))


def perturb(rng, T, sigma):
    out = T.copy()
    out[:3, 3] += rng.normal(0, sigma, 3)
    return out


@pytest.mark.parametrize("backend", ["batch", "isam2"])
def test_smoother_refines_poses_and_keeps_the_scale(backend):
    rng, pts, poses = scene()
    sm = KeyframeSmoother(F, SmootherConfig(lag_keyframes=5, backend=backend))
    obs = [observe(rng, pts, T) for T in poses]
    sm.add_keyframe(0, poses[0], prior=True)
    sm.add_keyframe(1, poses[1], scale_from=0)  # exact first baseline fixes the scale
    for i, X in enumerate(pts):
        noisy = X + rng.normal(0, 0.05, 3)
        assert sm.add_landmark(i, noisy, [(0, obs[0][i]), (1, obs[1][i])])
    sm.update()
    live = [0, 1]
    for k in range(2, len(poses)):
        live.append(k)
        guess = perturb(rng, poses[k], 0.05)
        sm.add_keyframe(k, guess, odometry_from=k - 1)
        for i in range(len(pts)):
            if not sm.add_observation(k, i, obs[k][i]):  # marginalised: re-add (as Odometry)
                sm.add_landmark(i, pts[i] + rng.normal(0, 0.05, 3), [(j, obs[j][i]) for j in live])
        sm.update()
        live = sorted(sm.keyframe_poses())
    live = sm.keyframe_poses()
    assert len(live) <= 5 and max(live) == len(poses) - 1
    err = [np.linalg.norm(live[k][:3, 3] - poses[k][:3, 3]) for k in live]
    # from 5 cm per-axis perturbations (8.7 cm rms), after many keyframes marginalised
    assert max(err) < 0.045


def test_landmarks_leave_with_their_oldest_keyframe():
    rng, pts, poses = scene(n_kf=5, n_pts=50)
    sm = KeyframeSmoother(F, SmootherConfig(lag_keyframes=3, backend="batch"))
    obs = [observe(rng, pts, T) for T in poses]
    sm.add_keyframe(0, poses[0], prior=True)
    sm.add_keyframe(1, poses[1], scale_from=0)
    for i in range(len(pts)):
        sm.add_landmark(i, pts[i], [(0, obs[0][i]), (1, obs[1][i])])
    sm.update()
    for k in range(2, 5):
        sm.add_keyframe(k, poses[k], odometry_from=k - 1)
        for i in range(len(pts)):
            sm.add_observation(k, i, obs[k][i])
        sm.update()
    assert sorted(sm.keyframe_poses()) == [2, 3, 4]
    # landmarks first seen by a marginalised keyframe are gone and take no observations
    assert sm.was_marginalized(0) and not sm.has_landmark(0)
    assert not sm.add_observation(4, 0, obs[4][0])
    assert sm.landmarks() == {}


def test_marginalised_landmark_can_come_back_with_new_observations():
    rng, pts, poses = scene(n_kf=8, n_pts=60, seed=1)
    sm = KeyframeSmoother(F, SmootherConfig(lag_keyframes=3, backend="batch"))
    obs = [observe(rng, pts, T) for T in poses]
    sm.add_keyframe(0, poses[0], prior=True)
    sm.add_keyframe(1, poses[1], scale_from=0)
    for i in range(len(pts)):
        sm.add_landmark(i, pts[i], [(0, obs[0][i]), (1, obs[1][i])])
    sm.update()
    readded = 0
    for k in range(2, 8):
        sm.add_keyframe(k, poses[k], odometry_from=k - 1)
        for i in range(len(pts)):
            if sm.has_landmark(i):
                sm.add_observation(k, i, obs[k][i])
            else:  # re-added with only the keyframes it did not use before
                readded += sm.add_landmark(i, pts[i], [(j, obs[j][i]) for j in range(k + 1)])
        sm.update()
        if k == 6:
            lms = sm.landmarks()
    assert readded == len(pts)  # all came back once two unused observations existed
    assert len(lms) == len(pts)
    rel = [np.linalg.norm(lms[i] - pts[i]) / np.linalg.norm(pts[i]) for i in lms]
    assert np.median(rel) < 0.05  # two views, 0.3 baseline at 5-12 depth


def test_memory_stays_bounded_over_many_keyframes():
    rng = np.random.default_rng(3)
    sm = KeyframeSmoother(F, SmootherConfig(lag_keyframes=4, backend="batch"))
    poses = []
    for k in range(40):
        T = np.eye(4)
        T[:3, 3] = [0.3 * k, 0.0, 0.0]
        poses.append(T)
    sm.add_keyframe(0, poses[0], prior=True)
    sizes = []
    for k in range(1, 40):
        if k == 1:
            sm.add_keyframe(k, poses[k], scale_from=0)
        else:
            sm.add_keyframe(k, poses[k], odometry_from=k - 1)
        # 30 new landmarks per keyframe, each seen by this keyframe and the previous one
        pts = rng.uniform([-4, -3, 5], [4, 3, 12], (30, 3)) + [0.3 * k, 0, 0]
        for j, X in enumerate(pts):
            lid = 1000 * k + j
            obs = [(i, observe(rng, X[None], poses[i])[0]) for i in (k - 1, k)]
            assert sm.add_landmark(lid, X, obs)
        sm.update()
        sizes.append(sm.stats())
    assert all(s["keyframes"] <= 4 for s in sizes)
    assert max(s["landmarks"] for s in sizes) <= 4 * 30
    assert sizes[-1]["bookkeeping"] <= 3 * 5 * 30


def test_bad_arguments():
    with pytest.raises(ValueError, match="focal"):
        KeyframeSmoother(0.0)
    with pytest.raises(ValueError, match="backend"):
        KeyframeSmoother(F, SmootherConfig(backend="gn"))
    with pytest.raises(ValueError, match="robust"):
        KeyframeSmoother(F, SmootherConfig(robust="tukey?", backend="batch"))
    sm = KeyframeSmoother(F)
    with pytest.raises(ValueError, match="shape"):
        sm.add_keyframe(0, np.eye(3))
    sm.add_keyframe(0, np.eye(4), prior=True)
    with pytest.raises(ValueError, match="already"):
        sm.add_keyframe(0, np.eye(4))
    with pytest.raises(ValueError, match="not in the window"):
        sm.add_keyframe(1, np.eye(4), scale_from=7)
    # a landmark seen by one keyframe only is refused (its depth would be unconstrained)
    assert not sm.add_landmark(3, np.array([0, 0, 5.0]), [(0, np.zeros(2))])


def test_make_smoother_builds_the_backend_the_config_names():
    assert isinstance(make_smoother(F), WindowBundleAdjuster)
    assert isinstance(make_smoother(F, SmootherConfig(backend="isam2")), KeyframeSmoother)
    with pytest.raises(ValueError, match="make_smoother"):
        KeyframeSmoother(F, SmootherConfig(backend="window"))


def test_window_refines_poses_and_keeps_the_scale_of_its_first_two_keyframes():
    rng, pts, poses = scene(n_kf=14)
    ba = WindowBundleAdjuster(F, SmootherConfig(lag_keyframes=6))
    obs = [observe(rng, pts, T) for T in poses]
    ba.add_keyframe(0, poses[0], prior=True)
    ba.add_keyframe(1, poses[1], scale_from=0)  # exact: gauge and scale
    for i, X in enumerate(pts):
        assert ba.add_landmark(i, X + rng.normal(0, 0.05, 3), [(0, obs[0][i]), (1, obs[1][i])])
    ba.update()
    errors = []
    for k in range(2, len(poses)):
        ba.add_keyframe(k, perturb(rng, poses[k], 0.05), odometry_from=k - 1)
        for i in range(len(pts)):
            assert ba.add_observation(k, i, obs[k][i])
        ba.update()
        errors.append(np.linalg.norm(ba.pose(k)[:3, 3] - poses[k][:3, 3]))
    window = ba.keyframe_poses()
    assert sorted(window) == list(range(len(poses) - 6, len(poses)))
    # 5 cm per-axis perturbations (8.7 cm rms), 0.5 px noise: each new keyframe lands within
    # 3 cm of the true pose over a 4 m path, in the scale of the first baseline (measured
    # 2.1 cm at most; the fixed-lag "batch" smoother on this scene: 11 cm)
    assert max(errors) < 0.03
    lms = ba.landmarks()
    rel = [np.linalg.norm(lms[i] - pts[i]) / np.linalg.norm(pts[i]) for i in lms]
    assert np.median(rel) < 0.01


def test_landmarks_of_ended_tracks_stay_while_a_kept_keyframe_sees_them():
    """A window of 3 keyframes and 1 held before it: the landmarks of tracks that ended at
    keyframe 1 keep constraining the window until keyframe 1 is dropped; held keyframes
    do not move."""
    rng, pts, poses = scene(n_kf=6, n_pts=40)
    ba = WindowBundleAdjuster(F, SmootherConfig(lag_keyframes=3, held_keyframes=1))
    obs = [observe(rng, pts, T) for T in poses]
    for k in range(2):
        ba.add_keyframe(k, poses[k])
    for i in range(len(pts)):
        ba.add_landmark(i, pts[i], [(0, obs[0][i]), (1, obs[1][i])])
    ba.update()
    ba.forget([0, 1])  # tracks 0 and 1 ended after keyframe 1
    for k in range(2, 6):
        ba.add_keyframe(k, perturb(rng, poses[k], 0.02) if k < 5 else poses[k])
        for i in range(2, len(pts)):
            ba.add_observation(k, i, obs[k][i])
        if k == 5:
            held = ba.pose(2).copy()
        ba.update()
        if k == 4:  # keyframes 1-4 are kept: 1 still sees them
            assert ba.has_landmark(0) and ba.has_landmark(1)
    assert sorted(ba.keyframe_poses()) == [3, 4, 5]
    np.testing.assert_array_equal(ba.pose(2), held)
    assert not ba.has_landmark(0) and not ba.add_observation(5, 0, obs[5][0])
    assert ba.stats() == {"keyframes": 3, "landmarks": 38, "bookkeeping": 4 * 38}


def test_a_keyframe_the_window_cannot_constrain_is_held():
    """A keyframe that observes no landmark (a pure rotation keyframe with new tracks only)
    would make the system singular; it is held at its pose instead."""
    rng, pts, poses = scene(n_kf=4, n_pts=60)
    ba = WindowBundleAdjuster(F, SmootherConfig(lag_keyframes=5))
    obs = [observe(rng, pts, T) for T in poses]
    for k in range(4):
        ba.add_keyframe(k, poses[k])
    for i in range(len(pts)):
        ba.add_landmark(i, pts[i], [(k, obs[k][i]) for k in (0, 1, 2)])
    ba.update()  # keyframe 3 has no observation
    np.testing.assert_allclose(ba.pose(3), poses[3])


def test_window_bad_arguments():
    with pytest.raises(ValueError, match="focal"):
        WindowBundleAdjuster(0.0)
    with pytest.raises(ValueError, match="lag_keyframes"):
        WindowBundleAdjuster(F, SmootherConfig(lag_keyframes=2))
    ba = WindowBundleAdjuster(F)
    with pytest.raises(ValueError, match="shape"):
        ba.add_keyframe(0, np.eye(3))
    ba.add_keyframe(0, np.eye(4))
    with pytest.raises(ValueError, match="already"):
        ba.add_keyframe(0, np.eye(4))
    with pytest.raises(ValueError, match="not in the window"):
        ba.add_keyframe(1, np.eye(4), scale_from=7)
    # a landmark seen by one keyframe only is refused (its depth would be unconstrained)
    assert not ba.add_landmark(3, np.array([0, 0, 5.0]), [(0, np.zeros(2))])
    assert not ba.add_observation(0, 3, np.zeros(2))
