"""Ground-truth point tracks from depth maps and poses (in memory or from a sequence on disk).

A point ``p`` of frame ``t`` is back-projected with frame ``t``'s depth, moved with
the GT poses and projected into frame ``t + k``. It is *visible* there when it
lands inside the image, in front of the camera, and not behind the surface that
frame ``t + k``'s depth map shows at that pixel (tolerance ``rel_tol * z + abs_tol``).
Depth is sampled by bilinear interpolation of *inverse* depth (exact inside one
plane, since 1/z is affine in pixel coordinates there), falling back to the
nearest pixel across depth discontinuities.

Depth on disk (``depth/<timestamp>.png``, listed in ``depth.txt``) is TUM RGB-D
style: uint16, metres * 5000 (0.2 mm steps, up to 13.1 m), 0 = no depth.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import yaml

from geometry.camera import camera_from_dict
from geometry.trajectory import read_tum
from synthetic.checks import as_points, as_pose
from synthetic.errors import SyntheticConfigError, SyntheticFileError

__all__ = ["DEPTH_SCALE", "SequenceGroundTruth", "gt_tracks", "load_depth", "sample_depth"]

DEPTH_SCALE = 5000.0  # uint16 units per metre (TUM RGB-D convention)
_NEAR = 0.05


def load_depth(path: str | Path) -> np.ndarray:
    """Read a uint16 depth PNG -> float32 metres, inf where 0 (no depth)."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise SyntheticFileError(
            f"depth image {str(path)!r} is missing or not a single-channel 16-bit PNG; "
            "re-render the sequence with write_depth=True"
        )
    depth = raw.astype(np.float32) / np.float32(DEPTH_SCALE)
    depth[raw == 0] = np.inf
    return depth


def sample_depth(depth: np.ndarray, points: np.ndarray, max_ratio: float = 1.02) -> np.ndarray:
    """z-depth at sub-pixel ``points`` (N, 2): bilinear in 1/z where the 4 neighbours agree
    (max/min <= ``max_ratio``), nearest pixel otherwise; inf outside the image."""
    h, w = depth.shape
    p = as_points(points, 2, "points")
    out = np.full(len(p), np.inf)
    ok = np.all(np.isfinite(p), 1)
    ok &= (p[:, 0] >= -0.5) & (p[:, 0] < w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] < h - 0.5)
    if not ok.any():
        return out
    x, y = p[ok, 0], p[ok, 1]
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h - 2)
    fx = np.clip(x - x0, 0, 1)
    fy = np.clip(y - y0, 0, 1)
    d = np.stack(
        [depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]], 1
    ).astype(np.float64)
    wts = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], 1)
    finite = np.all(np.isfinite(d), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        consistent = finite & (d.max(1) <= d.min(1) * max_ratio)
        bil = 1.0 / np.sum(wts / d, 1)
    xn = np.clip(np.rint(x).astype(np.int64), 0, w - 1)
    yn = np.clip(np.rint(y).astype(np.int64), 0, h - 1)
    nearest = depth[yn, xn].astype(np.float64)
    out[ok] = np.where(consistent, bil, nearest)
    return out


def gt_tracks(
    points: np.ndarray,
    depth1: np.ndarray,
    pose1: np.ndarray,
    pose2: np.ndarray,
    K: np.ndarray,
    depth2: np.ndarray | None = None,
    rel_tol: float = 0.01,
    abs_tol: float = 0.005,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2) float32 in view 2 of ``points`` of view 1, and visibility (N,) bool.

    ``depth1``/``depth2``: (H, W) z-depth maps in metres (inf = none); without
    ``depth2`` only the image bounds and the near plane decide visibility.
    Points with no depth in view 1 get position (-1, -1) and visible False.
    """
    pts = as_points(points, 2, "points")
    for name, d in (("depth1", depth1), ("depth2", depth2)):
        if d is not None and (np.ndim(d) != 2 or np.shape(d) != np.shape(depth1)):
            raise SyntheticConfigError(
                f"{name} must be an (H, W) depth map like depth1, got shape {np.shape(d)}"
            )
    pose1, pose2 = as_pose(pose1, "pose1"), as_pose(pose2, "pose2")
    h, w = depth1.shape
    z1 = sample_depth(depth1, pts)
    has = np.isfinite(z1)
    Kinv = np.linalg.inv(K)
    rays = np.concatenate([pts, np.ones((len(pts), 1))], 1) @ Kinv.T
    Xc1 = rays * np.where(has, z1, 1.0)[:, None]
    T21 = np.linalg.inv(pose2) @ pose1
    Xc2 = Xc1 @ T21[:3, :3].T + T21[:3, 3]
    z2 = Xc2[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv2 = (Xc2 @ K.T)[:, :2] / z2[:, None]
    visible = has & (z2 > _NEAR) & np.all(np.isfinite(uv2), 1)
    visible &= (uv2[:, 0] >= -0.5) & (uv2[:, 0] < w - 0.5)
    visible &= (uv2[:, 1] >= -0.5) & (uv2[:, 1] < h - 0.5)
    if depth2 is not None and visible.any():
        d2 = sample_depth(depth2, uv2[visible])
        visible[visible] = z2[visible] <= d2 * (1 + rel_tol) + abs_tol
    uv2[~has] = -1.0
    return np.nan_to_num(uv2, nan=-1.0).astype(np.float32), visible


def _read_list(path: Path) -> list[tuple[float, str]]:
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 2:
            raise SyntheticFileError(
                f"{path}:{lineno}: expected 'timestamp filename', got {line!r}"
            )
        try:
            rows.append((float(parts[0]), parts[1]))
        except ValueError as e:
            raise SyntheticFileError(f"{path}:{lineno}: bad timestamp {parts[0]!r}") from e
    return rows


class SequenceGroundTruth:
    """GT poses, depth maps and point tracks of a rendered sequence folder.

    >>> gt = SequenceGroundTruth("out/")
    >>> pts2, visible = gt.gt_tracks(points, t=0, k=5)   # frame indices
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        cam_file = self.path / "camera.yaml"
        if not cam_file.is_file():
            raise SyntheticFileError(f"{cam_file} is missing; is {self.path} a rendered sequence?")
        try:
            self.camera = camera_from_dict(yaml.safe_load(cam_file.read_text()))
        except (ValueError, yaml.YAMLError) as e:
            raise SyntheticFileError(f"{cam_file}: {e}") from e
        depth_list = self.path / "depth.txt"
        if not depth_list.is_file():
            raise SyntheticFileError(
                f"{depth_list} is missing: GT tracks need depth maps; re-render the sequence "
                "with write_depth=True (the default)"
            )
        self._depth = _read_list(depth_list)
        gt_file = self.path / "groundtruth.txt"
        try:
            traj = read_tum(gt_file)
        except (ValueError, OSError) as e:
            raise SyntheticFileError(f"{gt_file}: {e}") from e
        stamps = np.array([t for t, _ in self._depth])
        idx = np.searchsorted(traj.timestamps, stamps)
        idx = np.clip(idx, 0, len(traj) - 1)
        if len(traj) < len(stamps) or np.any(np.abs(traj.timestamps[idx] - stamps) > 1e-6):
            raise SyntheticFileError(
                f"{gt_file} does not hold a pose for every depth frame of {depth_list}; "
                "re-render the sequence"
            )
        self.timestamps = stamps
        self.poses = traj.poses[idx]
        self._load = lru_cache(maxsize=8)(self._load_depth)

    def __len__(self) -> int:
        return len(self._depth)

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def _load_depth(self, i: int) -> np.ndarray:
        return load_depth(self.path / self._depth[i][1])

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 z-depth of frame ``i`` in metres."""
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} is out of range 0..{len(self) - 1} of {self.path}")
        return self._load(i)

    def gt_tracks(
        self, points: np.ndarray, t: int, k: int = 1, rel_tol: float = 0.01
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 2) in frame ``t + k`` of ``points`` (N, 2) of frame ``t``, and
        visibility (occluded by the depth test, out of view or behind the camera -> False)."""
        j = t + k
        return gt_tracks(
            points, self.depth(t), self.poses[t], self.poses[j], self.K, self.depth(j), rel_tol
        )
