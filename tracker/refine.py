"""Photometric sub-pixel refinement of predicted positions (Lucas-Kanade from a prior).

The learned tracker finds the right 8x8 cell and a position inside it to about a
pixel; image gradients can do better than that locally. Starting from each
prediction, a short Lucas-Kanade iteration on the raw images moves the point to
the photometric optimum; a refinement is kept only where it converged and stayed
within ``max_shift`` px of the prediction, so LK can polish a match but never
replace the learned decision (cell, OCL) with its own.

Lucas-Kanade assumes constant brightness; between frames far apart (an anchor and the
current frame) exposure may change by 2x. So image 2 is first mapped to image 1's
brightness by one gain and bias, fitted robustly to the mean intensities of the windows
around the correspondences themselves (not to whole-image statistics, which change with
the content).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class RefineConfig:
    """Settings of the photometric refinement; the defaults work."""

    # LK window side (px). 11 rather than 15: across an anchor gap the patch deforms, and a
    # smaller window follows it better: tracking benchmark median error on easy 0.42 ->
    # 0.32 px; chosen for the front-end on the rendered tuning sequences (README, VO)
    window: int = 11
    levels: int = 1  # pyramid levels above the full resolution (prior is already close)
    iterations: int = 20
    max_shift: float = 3.0  # px: a larger move from the prediction is rejected
    max_error: float = 30.0  # mean absolute patch difference (grey levels) above this -> keep
    compensate_brightness: bool = True  # map image 2 to image 1's gain / bias before LK


def brightness_map(
    image1: np.ndarray, points1: np.ndarray, image2: np.ndarray, points2: np.ndarray, window: int
) -> tuple[float, float] | None:
    """Gain and bias (a, b) with image1 ~ a * image2 + b at the correspondences, from the mean
    intensity of a ``window`` box around each; None when too few points or no change."""
    if len(points1) < 8:
        return None
    k = (int(window), int(window))

    def box_means(image, pts):
        means = cv2.blur(image.astype(np.float32), k)
        h, w = image.shape[:2]
        xy = np.rint(pts).astype(np.int64)
        ok = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
        out = np.full(len(pts), np.nan, np.float32)
        out[ok] = means[xy[ok, 1], xy[ok, 0]]
        return out

    m1, m2 = box_means(image1, points1), box_means(image2, points2)
    ok = np.isfinite(m1) & np.isfinite(m2)
    for _ in range(2):  # least squares, then again without the worst residuals
        if ok.sum() < 8 or np.ptp(m2[ok]) < 1.0:
            return None
        # reduced major axis: both sides are noisy, least squares would shrink the gain
        a = float(np.std(m1[ok]) / max(np.std(m2[ok]), 1e-6))
        b = float(np.mean(m1[ok]) - a * np.mean(m2[ok]))
        resid = np.abs(m1 - (a * m2 + b))
        mad = float(np.median(resid[ok])) + 1e-3
        ok &= resid <= 3.0 * mad
    if not (0.2 <= a <= 5.0) or (abs(a - 1.0) < 0.03 and abs(b) < 3.0):
        return None
    return float(a), float(b)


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
    if config.compensate_brightness:
        gain = brightness_map(image1, points1.reshape(-1, 2), image2, refined, config.window)
        if gain is not None:
            mapped = image2.astype(np.float32) * gain[0] + (gain[1] + 0.5)
            image2 = np.clip(mapped, 0, 255).astype(np.uint8)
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
