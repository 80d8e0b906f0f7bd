"""Timestamped pose sequences (``world_T_camera``) and their TUM / KITTI text formats.

TUM: one pose per line, ``timestamp tx ty tz qx qy qz qw``; ``#`` starts a comment.
KITTI: one pose per line, the 3x4 row-major upper part of the 4x4 matrix (12 numbers).
Parse errors raise ValueError naming the file and line.
"""

from __future__ import annotations

from collections.abc import Sequence as _Seq
from os import PathLike
from pathlib import Path

import numpy as np

from geometry.so3 import (
    exp_so3,
    log_so3,
    make_pose,
    matrix_to_quat,
    quat_to_matrix,
    se3_inverse,
)

__all__ = ["Trajectory", "read_kitti", "read_tum", "write_kitti", "write_tum"]

_ORTHO_TOL = 1e-3  # allowed |R^T R - I| (KITTI / TUM files are rounded to ~1e-6 / 1e-4)


class Trajectory:
    """Poses ``(N, 4, 4)`` float64 world_T_camera at strictly increasing ``timestamps (N,)``.

    ``traj[i]`` is the 4x4 pose i (a copy); ``traj[a:b]``, ``traj[mask]`` and
    ``traj[index_array]`` give a new Trajectory.
    """

    def __init__(self, timestamps: np.ndarray | _Seq[float], poses: np.ndarray) -> None:
        ts = np.array(timestamps, dtype=np.float64).reshape(-1)
        P = np.array(poses, dtype=np.float64)
        if P.ndim != 3 or P.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (N, 4, 4), got {P.shape}")
        if len(ts) != len(P):
            raise ValueError(f"got {len(ts)} timestamps but {len(P)} poses; they must match")
        if not np.all(np.isfinite(ts)):
            raise ValueError("timestamps contain NaN or inf")
        if not np.all(np.isfinite(P)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(P), axis=(1, 2)))[0])
            raise ValueError(f"pose {bad} contains NaN or inf")
        if len(ts) > 1:
            d = np.diff(ts)
            if np.any(d <= 0):
                i = int(np.flatnonzero(d <= 0)[0])
                raise ValueError(
                    f"timestamps must be strictly increasing: timestamp {i + 1} "
                    f"({float(ts[i + 1])!r}) follows {float(ts[i])!r}; "
                    "sort them and drop duplicates"
                )
        if len(P):
            if np.max(np.abs(P[:, 3] - np.array([0.0, 0.0, 0.0, 1.0]))) > 1e-9:
                raise ValueError("poses must have bottom row [0, 0, 0, 1]")
            R = P[:, :3, :3]
            with np.errstate(over="ignore", invalid="ignore"):  # huge values: rejected below
                err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
                det = np.linalg.det(R)
            if np.any(err > _ORTHO_TOL) or np.any(~(det > 0)):
                i = int(np.flatnonzero((err > _ORTHO_TOL) | ~(det > 0))[0])
                raise ValueError(f"pose {i} has a rotation block that is not a rotation matrix")
        self.timestamps = ts
        self.poses = P

    # --- views ---------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """Camera centres in world, (N, 3)."""
        return self.poses[:, :3, 3].copy()

    @property
    def rotations(self) -> np.ndarray:
        """world_R_camera, (N, 3, 3)."""
        return self.poses[:, :3, :3].copy()

    @property
    def quaternions(self) -> np.ndarray:
        """(N, 4) unit quaternions (x, y, z, w), w >= 0."""
        return matrix_to_quat(self.poses[:, :3, :3]) if len(self) else np.zeros((0, 4))

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, key: int | slice | np.ndarray | list) -> np.ndarray | Trajectory:
        if isinstance(key, (int, np.integer)):
            return self.poses[key].copy()
        return Trajectory(self.timestamps[key], self.poses[key])

    def __repr__(self) -> str:
        if not len(self):
            return "Trajectory(0 poses)"
        return (
            f"Trajectory({len(self)} poses, t=[{self.timestamps[0]:.6f}, "
            f"{self.timestamps[-1]:.6f}])"
        )

    def copy(self) -> Trajectory:
        """A deep copy."""
        return Trajectory(self.timestamps, self.poses)

    # --- transforms ----------------------------------------------------------------------
    def transformed(self, T: np.ndarray, scale: float = 1.0) -> Trajectory:
        """Left-multiply a Sim(3): pose_i -> [R R_i | scale R t_i + t], with T = [R | t]."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"transform must be 4x4, got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        rot = R @ self.poses[:, :3, :3]
        pos = scale * self.positions @ R.T + t
        return Trajectory(self.timestamps, make_pose(rot, pos) if len(self) else self.poses)

    def relative_to_first(self) -> Trajectory:
        """Re-express every pose in the frame of the first pose (first pose = identity)."""
        if not len(self):
            return self.copy()
        return Trajectory(self.timestamps, se3_inverse(self.poses[0]) @ self.poses)

    # --- time association ----------------------------------------------------------------
    def match(self, timestamps: np.ndarray, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Nearest pose for each query time: (indices (M,) int64, covered (M,) bool).

        ``covered[j]`` is False where no pose lies within ``max_dt`` seconds of query j.
        """
        q = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        if not len(self):
            return np.zeros(len(q), dtype=np.int64), np.zeros(len(q), dtype=bool)
        right = np.clip(np.searchsorted(self.timestamps, q), 0, len(self) - 1)
        left = np.clip(right - 1, 0, len(self) - 1)
        dl = np.abs(q - self.timestamps[left])
        dr = np.abs(self.timestamps[right] - q)
        idx = np.where(dl <= dr, left, right).astype(np.int64)
        covered = np.abs(self.timestamps[idx] - q) <= max_dt
        return idx, covered

    def associate(self, timestamps: np.ndarray, max_dt: float = 0.02) -> Trajectory:
        """The trajectory at the query times, each the nearest pose within ``max_dt`` s.

        Raises ValueError naming the first uncovered query time if any is uncovered.
        """
        q = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        idx, covered = self.match(q, max_dt)
        if not np.all(covered):
            j = int(np.flatnonzero(~covered)[0])
            near = (
                f"nearest pose is {abs(self.timestamps[idx[j]] - q[j]):.4f} s away"
                if len(self)
                else "the trajectory is empty"
            )
            raise ValueError(
                f"{int(np.sum(~covered))} of {len(q)} query times have no pose within "
                f"{max_dt} s; first is t={q[j]:.6f} ({near})"
            )
        return Trajectory(q, self.poses[idx])

    def interpolate(self, timestamps: np.ndarray) -> Trajectory:
        """Poses at the query times: linear in position, geodesic (slerp) in rotation.

        Query times must lie within [first, last] timestamp, else ValueError.
        """
        q = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        if not len(self):
            raise ValueError("cannot interpolate an empty trajectory")
        out = (q < self.timestamps[0]) | (q > self.timestamps[-1])
        if np.any(out):
            j = int(np.flatnonzero(out)[0])
            raise ValueError(
                f"query time {q[j]:.6f} is outside the trajectory's time range "
                f"[{self.timestamps[0]:.6f}, {self.timestamps[-1]:.6f}]"
            )
        if len(self) == 1:
            return Trajectory(q, np.repeat(self.poses, len(q), axis=0))
        i1 = np.clip(np.searchsorted(self.timestamps, q, side="right"), 1, len(self) - 1)
        i0 = i1 - 1
        t0, t1 = self.timestamps[i0], self.timestamps[i1]
        a = ((q - t0) / (t1 - t0))[:, None]
        P0, P1 = self.poses[i0], self.poses[i1]
        pos = (1 - a) * P0[:, :3, 3] + a * P1[:, :3, 3]
        R0 = P0[:, :3, :3]
        dR = np.swapaxes(R0, 1, 2) @ P1[:, :3, :3]
        rot = R0 @ exp_so3(a * log_so3(dR))
        return Trajectory(q, make_pose(rot, pos))


# --- file formats ------------------------------------------------------------------------
def _numbers(path: Path, lineno: int, line: str, count: int, fmt: str) -> list[float]:
    parts = line.replace(",", " ").split()
    if len(parts) != count:
        raise ValueError(f"{path}:{lineno}: expected {count} numbers ({fmt}), got {len(parts)}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{path}:{lineno}: not a number in {line.strip()!r} ({fmt})") from None
    if not all(np.isfinite(vals)):
        raise ValueError(f"{path}:{lineno}: NaN or inf in {line.strip()!r}")
    return vals


def _lines(path: str | PathLike[str]) -> tuple[Path, list[tuple[int, str]]]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"trajectory file {p} does not exist or is not a file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read trajectory file {p}: {e}") from None
    rows = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if line:
            rows.append((n, line))
    if not rows:
        raise ValueError(f"trajectory file {p} holds no poses")
    return p, rows


def read_tum(path: str | PathLike[str]) -> Trajectory:
    """Read ``timestamp tx ty tz qx qy qz qw`` lines (``#`` comments, commas allowed)."""
    p, rows = _lines(path)
    fmt = "timestamp tx ty tz qx qy qz qw"
    data = np.array([_numbers(p, n, line, 8, fmt) for n, line in rows])
    with np.errstate(over="ignore"):
        qn = np.linalg.norm(data[:, 4:8], axis=1)
    if np.any(qn < 1e-6):
        n = rows[int(np.flatnonzero(qn < 1e-6)[0])][0]
        raise ValueError(f"{p}:{n}: quaternion has zero norm")
    if not np.all(np.isfinite(qn)):  # e.g. 1e308 components: the norm overflows
        n = rows[int(np.flatnonzero(~np.isfinite(qn))[0])][0]
        raise ValueError(f"{p}:{n}: quaternion is too large to normalise")
    d = np.diff(data[:, 0])
    if np.any(d <= 0):
        k = int(np.flatnonzero(d <= 0)[0])
        raise ValueError(
            f"{p}:{rows[k + 1][0]}: timestamp {float(data[k + 1, 0])!r} is not after the previous "
            f"one ({float(data[k, 0])!r}); timestamps must be strictly increasing"
        )
    poses = make_pose(quat_to_matrix(data[:, 4:8]), data[:, 1:4])
    return Trajectory(data[:, 0], poses)


def write_tum(path: str | PathLike[str], traj: Trajectory) -> None:
    """Write ``timestamp tx ty tz qx qy qz qw`` lines with a header comment."""
    q = traj.quaternions
    t = traj.positions
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for i in range(len(traj)):
        vals = " ".join(f"{v:.9f}" for v in (*t[i], *q[i]))
        lines.append(f"{traj.timestamps[i]:.6f} {vals}")
    Path(path).write_text("\n".join(lines) + "\n")


def read_kitti(
    path: str | PathLike[str], timestamps: np.ndarray | _Seq[float] | None = None
) -> Trajectory:
    """Read KITTI poses (12 numbers per line, 3x4 row-major).

    Without ``timestamps`` the poses get 0, 1, 2, ...; otherwise one per pose.
    """
    p, rows = _lines(path)
    fmt = "3x4 row-major pose, 12 numbers"
    data = np.array([_numbers(p, n, line, 12, fmt) for n, line in rows]).reshape(-1, 3, 4)
    poses = np.zeros((len(data), 4, 4))
    poses[:, :3] = data
    poses[:, 3, 3] = 1.0
    R = poses[:, :3, :3]
    with np.errstate(over="ignore", invalid="ignore"):  # huge values: rejected as not rotations
        err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
        bad = (err > _ORTHO_TOL) | ~(np.linalg.det(R) > 0)
    if np.any(bad):
        n = rows[int(np.flatnonzero(bad)[0])][0]
        raise ValueError(f"{p}:{n}: the 3x3 block is not a rotation matrix")
    if timestamps is None:
        ts = np.arange(len(poses), dtype=np.float64)
    else:
        ts = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        if len(ts) != len(poses):
            raise ValueError(f"{p} holds {len(poses)} poses but {len(ts)} timestamps were given")
    try:
        return Trajectory(ts, poses)
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None


def write_kitti(path: str | PathLike[str], traj: Trajectory) -> None:
    """Write KITTI poses (12 numbers per line, no timestamps)."""
    lines = [" ".join(f"{v:.9e}" for v in T[:3].ravel()) for T in traj.poses]
    Path(path).write_text("\n".join(lines) + ("\n" if lines else ""))
