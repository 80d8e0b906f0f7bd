"""Query points for training pairs: strong corners of image 1 mixed with random points."""

from __future__ import annotations

import cv2
import numpy as np

from tracker.data.homography import Labeler


def corner_points(image: np.ndarray, max_points: int, min_distance: float = 4.0) -> np.ndarray:
    """Shi-Tomasi corners of a grey uint8 image, strongest first, float32 (M, 2)."""
    if max_points <= 0:
        return np.zeros((0, 2), np.float32)
    corners = cv2.goodFeaturesToTrack(
        image, maxCorners=int(max_points), qualityLevel=0.005, minDistance=float(min_distance)
    )
    if corners is None:
        return np.zeros((0, 2), np.float32)
    return corners.reshape(-1, 2).astype(np.float32)


def select_queries(
    rng: np.random.Generator,
    image1: np.ndarray,
    label: Labeler,
    num_points: int,
    *,
    random_fraction: float = 0.25,
    include_occluded: bool = True,
    preferred: np.ndarray | None = None,
    max_tries: int = 6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Exactly ``num_points`` labelled queries, or None if the pair has too few usable points.

    ``preferred`` points (e.g. primitive corners) come first, then Shi-Tomasi corners, and
    ``random_fraction`` of the points are uniform random positions. Points the labeler calls
    ambiguous (near a border or an occlusion edge) are never used; with ``include_occluded``
    False only visible points are used. Returns (points1, points2, visible), shuffled.
    """
    h, w = image1.shape
    n_random = int(round(num_points * random_fraction))
    n_struct = num_points - n_random

    def usable(points1: np.ndarray):
        points2, visible, ambiguous = label(points1)
        keep = ~ambiguous
        if not include_occluded:
            keep &= visible
        return points1[keep], points2[keep], visible[keep]

    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    taken = 0
    if n_struct > 0:
        candidates = [corner_points(image1, 3 * n_struct)]
        order = rng.permutation(len(candidates[0]))
        candidates[0] = candidates[0][order]
        if preferred is not None and len(preferred):
            inside = (
                (preferred[:, 0] >= 0)
                & (preferred[:, 1] >= 0)
                & (preferred[:, 0] <= w - 1)
                & (preferred[:, 1] <= h - 1)
            )
            pref = preferred[inside].astype(np.float32)
            candidates.insert(0, pref[rng.permutation(len(pref))])
        p1, p2, vis = usable(np.concatenate(candidates, axis=0))
        p1, p2, vis = p1[:n_struct], p2[:n_struct], vis[:n_struct]
        parts.append((p1, p2, vis))
        taken += len(p1)
    for _ in range(max_tries):
        missing = num_points - taken
        if missing <= 0:
            break
        cand = rng.uniform([0.0, 0.0], [w - 1.0, h - 1.0], size=(2 * missing + 16, 2))
        p1, p2, vis = usable(cand.astype(np.float32))
        parts.append((p1[:missing], p2[:missing], vis[:missing]))
        taken += min(missing, len(p1))
    if taken < num_points:
        return None
    points1 = np.concatenate([p[0] for p in parts]).astype(np.float32)
    points2 = np.concatenate([p[1] for p in parts]).astype(np.float32)
    visible = np.concatenate([p[2] for p in parts]).astype(bool)
    order = rng.permutation(num_points)
    return points1[order], points2[order], visible[order]
