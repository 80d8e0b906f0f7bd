"""Umeyama alignment, ATE, RPE and the KITTI error on hand-made trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.metrics import (
    absolute_trajectory_error,
    align_trajectory,
    ate_rmse,
    estimate_alignment,
    kitti_error,
    path_length,
    relative_pose_error,
    umeyama_alignment,
)
from geometry.so3 import exp_so3, make_pose, quat_to_matrix
from geometry.trajectory import Trajectory


def curvy_traj(n: int = 50, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 4, n)
    pos = np.column_stack([np.cos(t) * 3, np.sin(2 * t), 0.3 * t])
    rot = exp_so3(np.column_stack([0.1 * t, 0.5 * np.sin(t), rng.normal(0, 0.05, n)]))
    return Trajectory(t, make_pose(rot, pos))


KNOWN_S = 2.5
KNOWN_R = quat_to_matrix(np.array([0.2, -0.4, 0.1, 0.9]))
KNOWN_T = np.array([1.0, -2.0, 0.5])


def test_umeyama_recovers_known_sim3():
    src = np.random.default_rng(0).normal(size=(40, 3))
    dst = KNOWN_S * src @ KNOWN_R.T + KNOWN_T
    s, R, t = umeyama_alignment(src, dst, with_scale=True)
    assert abs(s - KNOWN_S) < 1e-12
    np.testing.assert_allclose(R, KNOWN_R, atol=1e-12)
    np.testing.assert_allclose(t, KNOWN_T, atol=1e-12)
    # Without scale: rotation still recovered exactly when there is no scale change.
    s1, R1, t1 = umeyama_alignment(src, src @ KNOWN_R.T + KNOWN_T, with_scale=False)
    assert s1 == 1.0
    np.testing.assert_allclose(R1, KNOWN_R, atol=1e-12)
    np.testing.assert_allclose(t1, KNOWN_T, atol=1e-12)


def test_umeyama_reflection_guard_and_errors():
    # Planar points: the reflection case must still give a proper rotation.
    src = np.random.default_rng(1).normal(size=(20, 3))
    src[:, 2] = 0
    s, R, t = umeyama_alignment(src, src @ KNOWN_R.T, with_scale=True)
    assert abs(np.linalg.det(R) - 1) < 1e-12
    np.testing.assert_allclose(R, KNOWN_R, atol=1e-9)
    with pytest.raises(ValueError, match="at least 3"):
        umeyama_alignment(src[:2], src[:2])
    with pytest.raises(ValueError, match="same shape"):
        umeyama_alignment(src, src[:5])
    with pytest.raises(ValueError, match="identical"):
        umeyama_alignment(np.ones((5, 3)), src[:5])


def test_sim3_transformed_trajectory_aligns_to_zero():
    ref = curvy_traj()
    # est = ref expressed in another frame with another scale: ref = S * est.
    T = make_pose(KNOWN_R, KNOWN_T)
    est = ref.transformed(T, scale=KNOWN_S)
    s, R, t = estimate_alignment(est, ref, "sim3")
    assert abs(s - 1 / KNOWN_S) < 1e-9
    np.testing.assert_allclose(R, KNOWN_R.T, atol=1e-9)
    assert ate_rmse(est, ref, align="sim3") < 1e-9
    aligned = align_trajectory(est, ref, "sim3")
    np.testing.assert_allclose(aligned.poses, ref.poses, atol=1e-9)
    # SE(3) cannot undo the scale, no alignment is far off.
    assert ate_rmse(est, ref, align="se3") > 0.5
    assert ate_rmse(est, ref, align="none") > 1.0


def test_constant_offset_gives_known_ate():
    ref = curvy_traj()
    off = np.array([0.3, 0.0, 0.4])
    est = Trajectory(ref.timestamps, make_pose(ref.rotations, ref.positions + off))
    assert abs(ate_rmse(est, ref, align="none") - 0.5) < 1e-12
    assert ate_rmse(est, ref, align="se3") < 1e-9  # a translation is absorbed
    # Alternating +-d offsets along z: centroid unchanged, ATE = d with no alignment.
    d = 0.2
    z = np.where(np.arange(len(ref)) % 2 == 0, d, -d)
    shifted = ref.positions + z[:, None] * np.array([0.0, 0.0, 1.0])
    est2 = Trajectory(ref.timestamps, make_pose(ref.rotations, shifted))
    ate = absolute_trajectory_error(est2, ref, align="none")
    assert abs(ate.rmse - d) < 1e-12 and abs(ate.max - d) < 1e-12 and ate.errors.shape == (50,)


def test_scale_only_alignment():
    ref = curvy_traj()
    est = Trajectory(ref.timestamps, make_pose(ref.rotations, ref.positions * 0.25))
    s, R, t = estimate_alignment(est, ref, "scale")
    assert abs(s - 4.0) < 1e-12 and np.allclose(R, np.eye(3)) and np.allclose(t, 0)
    assert ate_rmse(est, ref, align="scale") < 1e-12


def test_rpe_known_per_step_error():
    # Reference moves 1 m along x per step; estimate moves 1.1 m and yaws 1 degree more.
    n = 20
    step_ref = make_pose(np.eye(3), np.array([1.0, 0.0, 0.0]))
    step_est = make_pose(exp_so3(np.radians([0.0, 0.0, 1.0])), np.array([1.1, 0.0, 0.0]))
    pr, pe = [np.eye(4)], [np.eye(4)]
    for _ in range(n - 1):
        pr.append(pr[-1] @ step_ref)
        pe.append(pe[-1] @ step_est)
    ts = np.arange(n, dtype=float)
    ref, est = Trajectory(ts, np.array(pr)), Trajectory(ts, np.array(pe))
    rpe = relative_pose_error(est, ref, delta=1, align="none")
    assert abs(rpe.trans_rmse - 0.1) < 1e-12 and abs(rpe.trans_mean - 0.1) < 1e-12
    assert abs(rpe.rot_rmse_deg - 1.0) < 1e-9 and abs(rpe.rot_mean_deg - 1.0) < 1e-9
    assert len(rpe.trans_errors) == n - 1
    # delta = 2: relative motion differs by 2 deg and translation error is known.
    rpe2 = relative_pose_error(est, ref, delta=2, align="none")
    assert abs(rpe2.rot_mean_deg - 2.0) < 1e-9
    expected = np.linalg.norm((step_est @ step_est)[:3, 3] - [2.0, 0, 0])
    assert abs(rpe2.trans_mean - expected) < 1e-12


def test_rpe_sim3_removes_scale_and_frame():
    ref = curvy_traj()
    est = ref.transformed(make_pose(KNOWN_R, KNOWN_T), scale=KNOWN_S)
    rpe = relative_pose_error(est, ref, delta=3, align="sim3")
    assert rpe.trans_rmse < 1e-9 and rpe.rot_rmse_deg < 1e-6
    # Rotation error is independent of the world frame even without alignment.
    assert relative_pose_error(est, ref, align="none").rot_rmse_deg < 1e-6
    assert relative_pose_error(est, ref, align="none").trans_rmse > 0.1


def test_metric_errors():
    ref = curvy_traj()
    with pytest.raises(ValueError, match="associate"):
        ate_rmse(ref[:10], ref)
    with pytest.raises(ValueError, match="unknown alignment"):
        ate_rmse(ref, ref, align="affine")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown alignment"):
        relative_pose_error(ref, ref, align="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="positive integer"):
        relative_pose_error(ref, ref, delta=0)
    with pytest.raises(ValueError, match="needs more than"):
        relative_pose_error(ref[:3], ref[:3], delta=3)


def test_path_length():
    ts = np.arange(4, dtype=float)
    pos = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 2], [3, 4, 2.0]])
    tr = Trajectory(ts, make_pose(np.repeat(np.eye(3)[None], 4, 0), pos))
    assert path_length(tr) == pytest.approx(7.0)
    assert path_length(tr[:1]) == 0.0


def _straight(n: int, step: np.ndarray, extra_yaw_deg: float = 0.0) -> Trajectory:
    """``n`` poses, each ``step`` (4x4 relative motion) after the last, plus a yaw of
    ``extra_yaw_deg`` per step."""
    rel = step @ make_pose(exp_so3(np.radians([0.0, extra_yaw_deg, 0.0])), np.zeros(3))
    poses = [np.eye(4)]
    for _ in range(n - 1):
        poses.append(poses[-1] @ rel)
    return Trajectory(np.arange(n, dtype=float), np.array(poses))


def test_kitti_error_of_a_hand_made_drive():
    # 100 m straight ahead (z forward) at 1 m per frame.
    ref = _straight(101, make_pose(np.eye(3), np.array([0.0, 0.0, 1.0])))
    # 10 % too far per frame: a 25 m segment ends 26 frames on (the first past 25 m),
    # 26 m driven vs 28.6 m estimated: 2.6 m off over the nominal 25 m.
    long = _straight(101, make_pose(np.eye(3), np.array([0.0, 0.0, 1.1])))
    err = kitti_error(long, ref, lengths=(25.0,), align="none")
    assert err.trans_percent == pytest.approx(100 * 2.6 / 25)
    assert err.rot_deg_per_100 == pytest.approx(0.0, abs=1e-9)
    assert err.segments == 75 and err.per_length[25.0][2] == 75  # starts 0..74
    # Sim(3) takes the scale away: a uniformly stretched estimate has no error.
    assert kitti_error(long, ref, lengths=(25.0,)).trans_percent == pytest.approx(0, abs=1e-9)
    # 0.1 deg of extra yaw per frame: 2.6 deg over a 25 m segment, 5.1 deg over 50 m.
    turning = _straight(101, make_pose(np.eye(3), np.array([0.0, 0.0, 1.0])), 0.1)
    err = kitti_error(turning, ref, lengths=(25.0, 50.0), align="none")
    r25, r50 = err.per_length[25.0][1], err.per_length[50.0][1]
    assert r25 == pytest.approx(100 * 2.6 / 25) and r50 == pytest.approx(100 * 5.1 / 50)
    assert err.segments == 75 + 50
    assert err.rot_deg_per_100 == pytest.approx((75 * r25 + 50 * r50) / 125)


def test_kitti_error_lengths_follow_the_path():
    ref = _straight(61, make_pose(np.eye(3), np.array([1.0, 0.0, 0.0])))  # 60 m
    est = ref.transformed(make_pose(KNOWN_R, KNOWN_T), scale=KNOWN_S)
    err = kitti_error(est, ref)
    assert err.lengths == (25.0, 50.0)
    assert err.trans_percent < 1e-9 and err.rot_deg_per_100 < 1e-6
    assert kitti_error(est, ref, step=10).segments == 4 + 1  # starts 0..30 and 0, by 10
    with pytest.raises(ValueError, match="shorter than the shortest"):
        kitti_error(ref[:20], ref[:20])
    with pytest.raises(ValueError, match="shorter than every"):
        kitti_error(ref, ref, lengths=(100.0,))
    with pytest.raises(ValueError, match="positive integer"):
        kitti_error(ref, ref, step=0)
    with pytest.raises(ValueError, match="associate"):
        kitti_error(ref[:10], ref)
