"""Re-detection: new keypoints where tracks have died, evenly spread over the image.

The same code path serves every tracker: ``tracker.detect`` (XFeat's keypoint head for
the learned tracker, Shi-Tomasi for KLT) is asked for candidates inside a mask that
excludes a disc of ``min_distance`` around every surviving track and a border strip.
Candidates are then bucketed on a coarse grid: each cell may hold up to its share of
the target count (surviving tracks included), so cells that lost their tracks are
filled first and texture-rich cells do not take every new point.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.base import Detections, Tracker

__all__ = ["RedetectConfig", "detection_mask", "entering", "redetect", "spread_select"]


@dataclass
class RedetectConfig:
    """How many tracks to keep alive and where new ones may start."""

    target_tracks: int = 512  # live tracks wanted after re-detection
    min_distance: float = 10.0  # px between a new point and any other track
    border: int = 8  # px strip along the image edge where no point starts
    grid: tuple[int, int] = (8, 6)  # spread buckets (columns, rows)
    redetect_below: float = 0.95  # re-detect when live < this fraction of the target
    oversample: int = 3  # candidates asked from the detector per missing track

    def __post_init__(self) -> None:
        if self.target_tracks < 1:
            raise ValueError(f"RedetectConfig.target_tracks must be >= 1, got {self.target_tracks}")
        if self.min_distance < 0 or self.border < 0:
            raise ValueError("RedetectConfig: min_distance and border must be >= 0")
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValueError(f"RedetectConfig.grid must be two positive ints, got {self.grid}")


def detection_mask(
    shape: tuple[int, int], points: np.ndarray, min_distance: float, border: int = 0
) -> np.ndarray:
    """uint8 (H, W) mask, 255 where a new point may start, 0 near ``points`` and the border."""
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    b = int(border)
    if 2 * b >= h or 2 * b >= w:
        return mask
    mask[b : h - b, b : w - b] = 255
    r = int(np.ceil(min_distance))
    if r > 0 and len(points):
        pts = np.asarray(points, np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        for x, y in np.round(pts).astype(np.int64):
            if -r <= x < w + r and -r <= y < h + r:
                cv2.circle(mask, (int(x), int(y)), r, 0, thickness=-1)
    return mask


def _cells(points: np.ndarray, shape: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    h, w = shape
    gx, gy = grid
    cx = np.clip((points[:, 0] + 0.5) * gx / w, 0, gx - 1).astype(np.int64)
    cy = np.clip((points[:, 1] + 0.5) * gy / h, 0, gy - 1).astype(np.int64)
    return cy * gx + cx


def spread_select(
    candidates: np.ndarray,
    existing: np.ndarray,
    want: int,
    shape: tuple[int, int],
    grid: tuple[int, int],
    target: int,
) -> np.ndarray:
    """Indices of up to ``want`` candidates (given strongest first), spread over ``grid``.

    Each grid cell has a quota of ``ceil(target / cells)`` points; the first pass takes
    candidates only in cells below their quota (counting ``existing`` tracks), the second
    pass fills up with the strongest remaining candidates.
    """
    if want <= 0 or len(candidates) == 0:
        return np.zeros(0, np.int64)
    ncell = grid[0] * grid[1]
    quota = int(np.ceil(target / ncell))
    counts = np.bincount(_cells(existing.reshape(-1, 2), shape, grid), minlength=ncell)
    counts = counts[:ncell].copy() if len(existing) else np.zeros(ncell, np.int64)
    cells = _cells(candidates, shape, grid)
    taken = np.zeros(len(candidates), bool)
    n = 0
    for i, c in enumerate(cells):
        if n >= want:
            break
        if counts[c] < quota:
            counts[c] += 1
            taken[i] = True
            n += 1
    if n < want:
        rest = np.flatnonzero(~taken)[: want - n]
        taken[rest] = True
    return np.flatnonzero(taken)


def entering(
    points: np.ndarray,
    track_points: np.ndarray,
    track_velocity: np.ndarray,
    shape: tuple[int, int],
    max_flow: float,
    neighbours: int = 8,
    min_inward: float = 0.5,
) -> np.ndarray:
    """Mask of the ``points`` that the flow carries into the image from their nearest edge.

    A point's flow is the median velocity (px / frame) of its ``neighbours`` nearest tracks;
    it enters when that flow points inward by more than ``min_inward`` px and is slower than
    ``max_flow`` px a frame. With fewer tracks than ``neighbours`` nothing enters.
    """
    points = np.asarray(points, np.float32).reshape(-1, 2)
    track_points = np.asarray(track_points, np.float32).reshape(-1, 2)
    if len(points) == 0 or len(track_points) < neighbours:
        return np.zeros(len(points), bool)
    h, w = shape
    x, y = points[:, 0], points[:, 1]
    gap = np.stack([x, w - 1 - x, y, h - 1 - y], 1)  # to the left, right, top, bottom edge
    inward = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], np.float32)[gap.argmin(1)]
    dist = np.linalg.norm(points[:, None] - track_points[None], axis=2)
    nearest = np.argpartition(dist, neighbours - 1, axis=1)[:, :neighbours]
    flow = np.median(np.asarray(track_velocity, np.float32)[nearest], axis=1)
    return ((flow * inward).sum(1) > min_inward) & (np.linalg.norm(flow, axis=1) < max_flow)


def redetect(
    tracker: Tracker,
    features,
    live_points: np.ndarray,
    config: RedetectConfig,
    edge_band: float | None = None,
) -> Detections:
    """New keypoints to bring the live tracks up to ``config.target_tracks`` (may be empty);
    with ``edge_band``, only within that many px of the image edge."""
    live_points = np.asarray(live_points, np.float32).reshape(-1, 2)
    want = config.target_tracks - len(live_points)
    if want <= 0 or len(live_points) >= config.redetect_below * config.target_tracks:
        return Detections.empty()
    shape = tuple(features.shape)
    mask = detection_mask(shape, live_points, config.min_distance, config.border)
    if edge_band is not None:
        e = int(edge_band)
        mask[e : shape[0] - e, e : shape[1] - e] = 0
    if not mask.any():
        return Detections.empty()
    ask = max(want * config.oversample, want)
    found = tracker.detect(features, ask, mask=mask, min_distance=config.min_distance)
    if len(found) == 0:
        return Detections.empty()
    pts = np.asarray(found.points, np.float32).reshape(-1, 2)
    scores = np.asarray(found.scores, np.float32).reshape(-1)
    # Guard against detectors that ignore the mask near its edge.
    xi = np.clip(np.round(pts[:, 0]).astype(np.int64), 0, shape[1] - 1)
    yi = np.clip(np.round(pts[:, 1]).astype(np.int64), 0, shape[0] - 1)
    ok = np.isfinite(pts).all(axis=1) & (mask[yi, xi] != 0)
    pts, scores = pts[ok], scores[ok]
    order = np.argsort(-scores, kind="stable")
    pts, scores = pts[order], scores[order]
    idx = spread_select(pts, live_points, want, shape, config.grid, config.target_tracks)
    return Detections(points=pts[idx], scores=scores[idx])
