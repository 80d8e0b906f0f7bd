"""Rotation helpers and the Trajectory container with its TUM / KITTI formats."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.so3 import (
    exp_so3,
    log_so3,
    make_pose,
    matrix_to_quat,
    project_to_so3,
    quat_to_matrix,
    rotation_angle,
    se3_inverse,
)
from geometry.trajectory import Trajectory, read_kitti, read_tum, write_kitti, write_tum


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return quat_to_matrix(q)


def random_traj(n: int = 30, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    ts = 100.0 + np.cumsum(rng.uniform(0.05, 0.15, n))
    return Trajectory(ts, make_pose(random_rotations(n, seed), rng.normal(size=(n, 3))))


# --- so3 ---------------------------------------------------------------------------------
def test_quaternion_roundtrip_and_sign():
    R = random_rotations(200)
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    q = matrix_to_quat(R)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(-q), R, atol=1e-12)
    # Non-unit quaternion is normalised.
    np.testing.assert_allclose(quat_to_matrix(3 * q[0]), R[0], atol=1e-12)


def test_quaternion_known_values():
    # 90 degrees about z: (x, y, z, w) = (0, 0, sin45, cos45).
    s = np.sqrt(0.5)
    R = quat_to_matrix(np.array([0, 0, s, s]))
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # 180 degrees rotations (w = 0) take the stable branches.
    for axis in np.eye(3):
        Rpi = exp_so3(np.pi * axis)
        q = matrix_to_quat(Rpi)
        np.testing.assert_allclose(np.abs(q[:3]), axis, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(q), Rpi, atol=1e-12)
    with pytest.raises(ValueError, match="zero norm"):
        quat_to_matrix(np.zeros(4))
    with pytest.raises(ValueError, match="shape"):
        quat_to_matrix(np.zeros(3))


def test_exp_log_and_angle():
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi - 1e-3, 50)
    w = axis * angle[:, None]
    R = exp_so3(w)
    np.testing.assert_allclose(log_so3(R), w, atol=1e-9)
    np.testing.assert_allclose(rotation_angle(R), angle, atol=1e-9)
    assert rotation_angle(np.eye(3)) == 0.0
    assert abs(rotation_angle(exp_so3(np.array([0, 0, 1e-9]))) - 1e-9) < 1e-15
    np.testing.assert_allclose(exp_so3(np.zeros(3)), np.eye(3))


def test_poses_inverse_and_projection():
    R = random_rotations(10)
    t = np.random.default_rng(1).normal(size=(10, 3))
    T = make_pose(R, t)
    np.testing.assert_allclose(se3_inverse(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(se3_inverse(T[0]), np.linalg.inv(T[0]), atol=1e-12)
    noisy = R[0] + 1e-4
    P = project_to_so3(noisy)
    assert abs(np.linalg.det(P) - 1) < 1e-12 and np.abs(P - R[0]).max() < 1e-3
    with pytest.raises(ValueError):
        make_pose(R, t[:3])


# --- Trajectory --------------------------------------------------------------------------
def test_trajectory_basics():
    tr = random_traj(10)
    assert len(tr) == 10
    assert tr.positions.shape == (10, 3)
    np.testing.assert_allclose(tr[3], tr.poses[3])
    sub = tr[2:5]
    assert isinstance(sub, Trajectory) and len(sub) == 3
    np.testing.assert_allclose(sub.timestamps, tr.timestamps[2:5])
    assert len(tr[np.array([0, 4, 9])]) == 3
    assert len(tr[tr.timestamps > tr.timestamps[4]]) == 5
    rel = tr.relative_to_first()
    np.testing.assert_allclose(rel[0], np.eye(4), atol=1e-12)


@pytest.mark.parametrize(
    ("ts", "poses", "message"),
    [
        ([0.0, 1.0], np.eye(4)[None].repeat(3, 0), "match"),
        ([0.0, 1.0, 1.0], np.eye(4)[None].repeat(3, 0), "strictly increasing"),
        ([0.0, 2.0, 1.0], np.eye(4)[None].repeat(3, 0), "strictly increasing"),
        ([0.0], np.eye(3)[None], r"\(N, 4, 4\)"),
        ([0.0], np.full((1, 4, 4), np.nan), "NaN"),
        ([0.0], 2 * np.eye(4)[None], "bottom row|rotation"),
        ([float("nan")], np.eye(4)[None], "NaN"),
    ],
)
def test_trajectory_validation(ts, poses, message):
    with pytest.raises(ValueError, match=message):
        Trajectory(ts, poses)


def test_trajectory_rejects_non_rotation():
    P = np.eye(4)[None].copy()
    P[0, :3, :3] *= 1.5
    with pytest.raises(ValueError, match="rotation"):
        Trajectory([0.0], P)


def test_associate_and_match():
    tr = Trajectory(np.arange(10) * 0.1, make_pose(random_rotations(10), np.zeros((10, 3))))
    q = np.array([0.001, 0.19, 0.52, 0.9])
    idx, ok = tr.match(q, max_dt=0.015)
    assert idx.tolist() == [0, 2, 5, 9] and ok.tolist() == [True, True, False, True]
    got = tr.associate(q[[0, 1, 3]], max_dt=0.015)
    np.testing.assert_allclose(got.timestamps, q[[0, 1, 3]])
    np.testing.assert_allclose(got.poses, tr.poses[[0, 2, 9]])
    with pytest.raises(ValueError, match=r"1 of 4 query times .* t=0\.520000"):
        tr.associate(q, max_dt=0.015)
    with pytest.raises(ValueError, match="no pose"):
        tr.associate([5.0], max_dt=0.02)


def test_interpolate():
    R0, R1 = np.eye(3), exp_so3(np.array([0.0, 0.0, 1.0]))
    tr = Trajectory([0.0, 1.0], make_pose(np.stack([R0, R1]), np.array([[0, 0, 0], [2, 4, 6.0]])))
    mid = tr.interpolate([0.0, 0.25, 1.0])
    np.testing.assert_allclose(mid.positions[1], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(mid.rotations[1], exp_so3(np.array([0, 0, 0.25])), atol=1e-12)
    np.testing.assert_allclose(mid.poses[[0, 2]], tr.poses, atol=1e-12)
    with pytest.raises(ValueError, match="outside"):
        tr.interpolate([1.5])


def test_transformed_is_sim3():
    tr = random_traj(5)
    R = exp_so3(np.array([0.1, -0.2, 0.3]))
    T = make_pose(R, np.array([1.0, 2.0, 3.0]))
    out = tr.transformed(T, scale=2.0)
    np.testing.assert_allclose(out.positions, 2.0 * tr.positions @ R.T + [1, 2, 3])
    np.testing.assert_allclose(out.rotations, R @ tr.rotations)


# --- files -------------------------------------------------------------------------------
def test_tum_roundtrip(tmp_path):
    tr = random_traj(25)
    p = tmp_path / "traj.txt"
    write_tum(p, tr)
    again = read_tum(p)
    np.testing.assert_allclose(again.timestamps, tr.timestamps, atol=1e-6)
    np.testing.assert_allclose(again.poses, tr.poses, atol=1e-8)


def test_tum_comments_commas_and_sign_flip(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text(
        "# ground truth\n# timestamp tx ty tz qx qy qz qw\n\n"
        "1.0 0 0 0 0 0 0 1\n"
        "2.0, 1, 2, 3, 0, 0, 0, -1  # same rotation, flipped sign\n"
    )
    tr = read_tum(p)
    assert len(tr) == 2
    np.testing.assert_allclose(tr.rotations[1], np.eye(3))
    np.testing.assert_allclose(tr.positions[1], [1, 2, 3])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", r"gt\.txt:2: expected 8 numbers"),
        ("1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n", r"gt\.txt:2: not a number"),
        ("1 0 0 0 0 0 0 0\n", r"gt\.txt:1: quaternion has zero norm"),
        ("# only comments\n", "holds no poses"),
        ("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", r"gt\.txt:2: timestamp .* strictly"),
        ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", r"gt\.txt:2: timestamp"),
        ("1 0 0 nan 0 0 0 1\n", r"gt\.txt:1: NaN"),
    ],
)
def test_tum_errors(tmp_path, text, message):
    p = tmp_path / "gt.txt"
    p.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_tum(p)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_tum(tmp_path / "nope.txt")
    with pytest.raises(ValueError, match="does not exist"):
        read_kitti(tmp_path / "nope.txt")


def test_kitti_roundtrip(tmp_path):
    tr = random_traj(12)
    p = tmp_path / "poses.txt"
    write_kitti(p, tr)
    again = read_kitti(p)
    np.testing.assert_allclose(again.timestamps, np.arange(12))
    np.testing.assert_allclose(again.poses, tr.poses, atol=1e-8)
    timed = read_kitti(p, timestamps=tr.timestamps)
    np.testing.assert_allclose(timed.timestamps, tr.timestamps)
    with pytest.raises(ValueError, match="12 poses but 3 timestamps"):
        read_kitti(p, timestamps=[0.0, 1.0, 2.0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 0 0 0 0 1 0 0 0 0 1\n", r"poses\.txt:1: expected 12 numbers"),
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 one 0\n", r"poses\.txt:2: not a number"),
        ("2 0 0 0 0 1 0 0 0 0 1 0\n", r"poses\.txt:1: .* not a rotation"),
    ],
)
def test_kitti_errors(tmp_path, text, message):
    p = tmp_path / "poses.txt"
    p.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_kitti(p)
