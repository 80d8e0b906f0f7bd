"""KLT baseline: OpenCV pyramidal Lucas-Kanade with a forward-backward check.

OpenCV 5.1's Python binding of ``calcOpticalFlowPyrLK`` accepts only images, not the
pyramid list of ``buildOpticalFlowPyramid`` (checked: "prevImg is not a numpy array"),
so ``prepare`` keeps the validated image and LK builds its pyramid internally.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tracker.base import (
    Detections,
    Tracker,
    TrackOutput,
    TrackStatus,
    check_image,
    check_mask,
    check_points,
    check_prediction,
    inside_image,
    select_spread,
    with_overrides,
)
from tracker.errors import TrackerInputError


@dataclass
class KLTConfig:
    """Pyramidal LK and Shi-Tomasi settings."""

    win_size: int = 21  # LK window side (pixels)
    max_level: int = 3  # pyramid levels above the base image (4 levels in all)
    max_iterations: int = 30  # LK iterations per level, at most
    epsilon: float = 0.01  # LK stops when a step moves the point less than this (px)
    min_eig_threshold: float = 1e-4  # LK drops points whose gradient matrix is this flat
    fb_check: bool = True  # track back to image 1 and compare
    fb_threshold: float = 1.0  # px: forward-backward error above this -> FB_FAILED
    quality_level: float = 0.01  # Shi-Tomasi: fraction of the best corner response
    block_size: int = 3  # Shi-Tomasi: neighbourhood of the corner response (px)


@dataclass
class KLTFeatures:
    """Per-frame data of the KLT tracker."""

    image: np.ndarray
    shape: tuple[int, int]


class KLTTracker(Tracker):
    """OpenCV pyramidal Lucas-Kanade tracker behind the common `Tracker` interface."""

    name = "klt"

    def __init__(self, config: KLTConfig | None = None, **overrides) -> None:
        config = with_overrides(config or KLTConfig(), overrides)
        if config.win_size < 3 or config.max_level < 0:
            raise TrackerInputError("KLTConfig: win_size must be >= 3 and max_level >= 0")
        self.config = config
        self._criteria = (
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
            config.max_iterations,
            config.epsilon,
        )

    def prepare(self, image: np.ndarray) -> KLTFeatures:
        image = check_image(image)
        return KLTFeatures(image=image, shape=(int(image.shape[0]), int(image.shape[1])))

    def _lk(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray, start: np.ndarray | None = None):
        """LK of ``pts`` from ``a`` into ``b``, from ``start`` (N, 2) positions if given."""
        win = (self.config.win_size, self.config.win_size)
        flags = 0 if start is None else cv2.OPTFLOW_USE_INITIAL_FLOW
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(
            a,
            b,
            pts.reshape(-1, 1, 2),
            None if start is None else start.reshape(-1, 1, 2).copy(),
            flags=flags,
            winSize=win,
            maxLevel=self.config.max_level,
            criteria=self._criteria,
            minEigThreshold=self.config.min_eig_threshold,
        )
        return nxt.reshape(-1, 2).astype(np.float32), st.reshape(-1).astype(bool)

    def track(
        self,
        prev: KLTFeatures,
        points: np.ndarray,
        cur: KLTFeatures,
        predicted: np.ndarray | None = None,
        guesses: np.ndarray | None = None,
    ) -> TrackOutput:
        """LK from ``predicted`` where given, else from ``points``; ``guesses`` are ignored
        (no match score to choose by)."""
        pts = check_points(points)
        n = len(pts)
        if n == 0:
            return TrackOutput.empty()
        predicted = check_prediction(predicted, n)
        if prev.shape != cur.shape:
            raise TrackerInputError(
                f"track: image sizes differ ({prev.shape} vs {cur.shape}); "
                "KLT tracks between frames of one camera"
            )
        out_pts = np.full((n, 2), np.nan, np.float32)
        status = np.full(n, TrackStatus.INVALID, np.uint8)
        confidence = np.zeros(n, np.float32)
        valid = inside_image(pts, prev.shape)
        if not valid.any():
            return TrackOutput(out_pts, status, confidence)
        idx = np.flatnonzero(valid)
        q = pts[idx]
        start = None
        if predicted is not None:  # LK starts at the prior (at the point where it has none)
            start = np.where(np.isfinite(predicted[idx]), predicted[idx], q)
        fwd, ok = self._lk(prev.image, cur.image, q, start)
        out_pts[idx] = fwd
        status[idx] = np.where(ok, TrackStatus.TRACKED, TrackStatus.LOW_CONFIDENCE)
        fb_err = np.zeros(len(idx), np.float32)
        if self.config.fb_check and ok.any():
            back, ok_back = self._lk(cur.image, prev.image, fwd, None if start is None else q)
            fb_err = np.linalg.norm(back - q, axis=1)
            fb_err[~ok_back] = np.inf
            failed = ok & ~(fb_err <= self.config.fb_threshold)
            status[idx[failed]] = TrackStatus.FB_FAILED
            conf = np.exp(-fb_err / max(self.config.fb_threshold, 1e-6))
        else:
            conf = np.ones(len(idx), np.float32)
        confidence[idx] = np.where(ok, conf, 0.0).astype(np.float32)
        left = ok & ~inside_image(fwd, cur.shape)
        status[idx[left]] = TrackStatus.OCCLUDED
        return TrackOutput(out_pts, status, confidence)

    def detect(
        self,
        features: KLTFeatures,
        max_points: int,
        mask: np.ndarray | None = None,
        min_distance: float = 8.0,
    ) -> Detections:
        if max_points <= 0:
            return Detections.empty()
        mask = check_mask(mask, features.shape)
        if mask is not None and not mask.any():
            return Detections.empty()
        # Over-ask, then pick an even spread among the candidates.
        corners = cv2.goodFeaturesToTrack(
            features.image,
            maxCorners=int(max_points) * 4,
            qualityLevel=self.config.quality_level,
            minDistance=max(float(min_distance), 1.0),
            mask=mask,
            blockSize=self.config.block_size,
        )
        if corners is None or len(corners) == 0:
            return Detections.empty()
        corners = corners.reshape(-1, 2).astype(np.float32)
        eig = cv2.cornerMinEigenVal(features.image, self.config.block_size)
        xi = np.clip(np.round(corners[:, 0]).astype(int), 0, features.shape[1] - 1)
        yi = np.clip(np.round(corners[:, 1]).astype(int), 0, features.shape[0] - 1)
        scores = eig[yi, xi].astype(np.float32)
        return select_spread(corners, scores, max_points, min_distance, features.shape, mask)
