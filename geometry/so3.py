"""Small rotation and rigid-transform helpers (numpy, float64, vectorised).

Quaternions are ``(x, y, z, w)`` (TUM order), Hamilton convention. Functions
accept a single item or a stack (leading axis N) and return the same rank.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "exp_so3",
    "hat",
    "log_so3",
    "make_pose",
    "matrix_to_quat",
    "project_to_so3",
    "quat_to_matrix",
    "rotation_angle",
    "se3_inverse",
]


def _as_float(a: np.ndarray | list, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf; pass finite values")
    return arr


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(x, y, z, w) quaternion(s) (4,) or (N, 4) -> rotation matrix (3, 3) or (N, 3, 3).

    The quaternion is normalised first, so q and -q give the same matrix.
    """
    q = _as_float(q, "quaternion")
    if q.shape[-1:] != (4,) or q.ndim not in (1, 2):
        raise ValueError(f"quaternion must have shape (4,) or (N, 4), got {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("quaternion has zero norm; pass a unit quaternion (x, y, z, w)")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) or (N, 3, 3) -> unit quaternion (x, y, z, w) with w >= 0.

    Uses the numerically stable branch (largest diagonal term) per matrix.
    """
    R = _as_float(R, "rotation")
    if R.shape[-2:] != (3, 3) or R.ndim not in (2, 3):
        raise ValueError(f"rotation must have shape (3, 3) or (N, 3, 3), got {R.shape}")
    M = R.reshape(-1, 3, 3)
    tr = np.trace(M, axis1=1, axis2=2)
    # Four candidate "4*component^2" values; pick the largest for stability.
    cand = np.stack(
        [
            1 + 2 * M[:, 0, 0] - tr,
            1 + 2 * M[:, 1, 1] - tr,
            1 + 2 * M[:, 2, 2] - tr,
            1 + tr,
        ],
        axis=1,
    )
    best = np.argmax(cand, axis=1)
    q = np.empty((len(M), 4))
    for k in range(4):
        sel = best == k
        if not np.any(sel):
            continue
        m = M[sel]
        s = 2.0 * np.sqrt(np.maximum(cand[sel, k], 1e-300))  # s = 4 * |component|
        if k == 3:
            q[sel] = np.stack(
                [
                    (m[:, 2, 1] - m[:, 1, 2]) / s,
                    (m[:, 0, 2] - m[:, 2, 0]) / s,
                    (m[:, 1, 0] - m[:, 0, 1]) / s,
                    s / 4,
                ],
                axis=1,
            )
        elif k == 0:
            q[sel] = np.stack(
                [
                    s / 4,
                    (m[:, 0, 1] + m[:, 1, 0]) / s,
                    (m[:, 0, 2] + m[:, 2, 0]) / s,
                    (m[:, 2, 1] - m[:, 1, 2]) / s,
                ],
                axis=1,
            )
        elif k == 1:
            q[sel] = np.stack(
                [
                    (m[:, 0, 1] + m[:, 1, 0]) / s,
                    s / 4,
                    (m[:, 1, 2] + m[:, 2, 1]) / s,
                    (m[:, 0, 2] - m[:, 2, 0]) / s,
                ],
                axis=1,
            )
        else:
            q[sel] = np.stack(
                [
                    (m[:, 0, 2] + m[:, 2, 0]) / s,
                    (m[:, 1, 2] + m[:, 2, 1]) / s,
                    s / 4,
                    (m[:, 1, 0] - m[:, 0, 1]) / s,
                ],
                axis=1,
            )
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape(R.shape[:-2] + (4,))


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of vector(s) (3,) or (N, 3)."""
    w = np.asarray(w, dtype=np.float64)
    z = np.zeros(w.shape[:-1])
    x, y, zz = np.moveaxis(w, -1, 0)
    return np.stack([z, -zz, y, zz, z, -x, -y, x, z], axis=-1).reshape(w.shape[:-1] + (3, 3))


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation vector(s) (axis * angle in radians) (3,) or (N, 3) -> rotation matrix."""
    w = _as_float(w, "rotation vector")
    if w.shape[-1:] != (3,) or w.ndim not in (1, 2):
        raise ValueError(f"rotation vector must have shape (3,) or (N, 3), got {w.shape}")
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = hat(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) or (N, 3, 3) -> rotation vector (3,) or (N, 3).

    Goes through the quaternion, which is well conditioned near 0 and pi.
    """
    q = matrix_to_quat(R)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    scale = np.where(s < 1e-12, 2.0, angle / np.where(s < 1e-12, 1.0, s))
    return v * scale


def rotation_angle(R: np.ndarray) -> np.ndarray | float:
    """Rotation angle in radians, in [0, pi], of matrix (3, 3) or matrices (N, 3, 3)."""
    R = _as_float(R, "rotation")
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got {R.shape}")
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(vee, axis=-1) / 2.0
    angle = np.arctan2(sin, cos)
    return float(angle) if angle.ndim == 0 else angle


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (Frobenius) to a 3x3 matrix or stack, via SVD."""
    M = _as_float(M, "matrix")
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(M.shape[:-1])
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vt


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build 4x4 pose(s) from rotation (3, 3) / (N, 3, 3) and translation (3,) / (N, 3)."""
    R = _as_float(R, "rotation")
    t = _as_float(t, "translation")
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,) or R.shape[:-2] != t.shape[:-1]:
        raise ValueError(
            f"make_pose needs R (..., 3, 3) and t (..., 3) with the same leading shape, "
            f"got {R.shape} and {t.shape}"
        )
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (4, 4) or (N, 4, 4), using R^T (no general inverse)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"pose must have shape (..., 4, 4), got {T.shape}")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    t = T[..., :3, 3]
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, t))
