"""Argument checks shared by the renderer's public functions (clear errors, not numpy's)."""

from __future__ import annotations

import numpy as np

from synthetic.errors import SyntheticConfigError

__all__ = ["as_points", "as_pose"]


def as_points(a: object, dim: int, name: str) -> np.ndarray:
    """``a`` as float64 (N, dim); a single point (dim,) becomes (1, dim)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise SyntheticConfigError(f"{name} must have shape (N, {dim}), got {np.shape(a)}")
    return arr


def as_pose(pose: object, name: str = "pose") -> np.ndarray:
    """``pose`` as a finite float64 4x4 world_T_camera matrix."""
    T = np.asarray(pose, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise SyntheticConfigError(
            f"{name} must be a finite 4x4 world_T_camera matrix, got shape {T.shape}"
        )
    return T
