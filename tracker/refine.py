"""Photometric sub-pixel refinement of predicted positions (Lucas-Kanade from a prior).

The learned tracker finds the right 8x8 cell and a position inside it to about a
pixel; image gradients can do better than that locally. Starting from each
prediction, a short Lucas-Kanade iteration on the raw images moves the point to
the photometric optimum; a refinement is kept only where it converged and stayed
within ``max_shift`` px of the prediction, so LK can polish a match but never
replace the learned decision (cell, OCL) with its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class RefineConfig:
    """Settings of the photometric refinement; the defaults work."""

    window: int = 15  # LK window side (px)
    levels: int = 1  # pyramid levels above the full resolution (prior is already close)
    iterations: int = 20
    max_shift: float = 3.0  # px: a larger move from the prediction is rejected
    max_error: float = 30.0  # mean absolute patch difference (grey levels) above this -> keep


def refine_positions(
    image1: np.ndarray,
    points1: np.ndarray,
    image2: np.ndarray,
    predicted: np.ndarray,
    config: RefineConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine ``predicted`` (N,2) positions in ``image2`` of ``points1`` in ``image1``.

    Returns the refined positions (float32, a copy) and a bool mask of the points
    whose refinement was accepted; the others keep their predicted position.
    """
    config = config or RefineConfig()
    refined = np.array(predicted, dtype=np.float32, copy=True).reshape(-1, 2)
    n = len(refined)
    accepted = np.zeros(n, bool)
    if n == 0 or image1.shape[:2] != image2.shape[:2]:  # LK needs one image size
        return refined, accepted
    p1 = np.ascontiguousarray(points1, dtype=np.float32).reshape(-1, 1, 2)
    p2 = refined.reshape(-1, 1, 2).copy()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, config.iterations, 0.01)
    out, status, error = cv2.calcOpticalFlowPyrLK(
        image1,
        image2,
        p1,
        p2,
        winSize=(config.window, config.window),
        maxLevel=config.levels,
        criteria=criteria,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    out = out.reshape(-1, 2)
    shift = np.linalg.norm(out - refined, axis=1)
    accepted = (
        (status.ravel() == 1)
        & np.isfinite(out).all(axis=1)
        & (shift <= config.max_shift)
        & (error.ravel() <= config.max_error)
    )
    refined[accepted] = out[accepted]
    return refined, accepted
