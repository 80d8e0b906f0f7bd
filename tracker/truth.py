"""A tracker that reads the answer off a rendered sequence's ground truth.

Running the front-end on it separates the odometry's error from the tracker's: with exact
tracks only the odometry's own error is left; with ``noise_px`` it shows how the odometry
reacts to track noise of a known kind and size::

    from tracker.truth import TruthTracker
    cfg = VOConfig().override(["frontend.anchored=false"])
    frontend = Frontend(seq.camera, cfg, tracker=TruthTracker("seq/", noise_px=0.3, drift=True))

Frames must be passed to ``prepare`` in sequence order, starting at frame 0 (the front-end
does this). New points are Shi-Tomasi corners, as for KLT.

`CorrectedTracker` goes the other way: a real tracker decides which tracks live, end and
are born, and the ground truth replaces some of its positions (all, only its wrong
matches, or only its small errors), which says which part of its error costs the odometry
what (``experiments/scale_drift.py --correct``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from synthetic.tracks import SequenceGroundTruth
from tracker.base import TrackOutput, TrackStatus, check_points, inside_image
from tracker.errors import TrackerInputError
from tracker.klt import KLTFeatures, KLTTracker

__all__ = ["CorrectedTracker", "TruthTracker"]

CORRECTIONS = ("all", "wrong", "small")


@dataclass
class TruthFeatures(KLTFeatures):
    index: int = 0  # frame of the sequence


class TruthTracker(KLTTracker):
    """Ground-truth point motion (depth test for occlusion), plus optional Gaussian noise.

    ``drift=False``: each output is the true position plus fresh noise (white, per axis
    ``noise_px``). ``drift=True``: noise is added to each frame-to-frame step, so a track's
    error is a random walk that grows with its age, as a real tracker's does.
    """

    name = "truth"

    def __init__(self, sequence: str | Path, noise_px: float = 0.0, drift: bool = False, seed=0):
        super().__init__()
        if not noise_px >= 0:
            raise ValueError(f"noise_px must be >= 0, got {noise_px}")
        self.truth = SequenceGroundTruth(sequence)
        self.noise_px = float(noise_px)
        self.drift = bool(drift)
        self._rng = np.random.default_rng(seed)
        self._next = 0
        self._true: dict[int, dict[bytes, np.ndarray]] = {}  # frame -> output -> true point

    def prepare(self, image: np.ndarray) -> TruthFeatures:
        if self._next >= len(self.truth):
            raise TrackerInputError(
                f"TruthTracker: frame {self._next} is past the {len(self.truth)} frames of "
                f"{self.truth.path}"
            )
        base = super().prepare(image)
        self._next += 1
        return TruthFeatures(base.image, base.shape, self._next - 1)

    def track(self, prev, points, cur, predicted=None, guesses=None) -> TrackOutput:
        pts = check_points(points)
        n = len(pts)
        if n == 0:
            return TrackOutput.empty()
        known = self._true.get(prev.index, {})
        start = pts if self.drift else np.stack([known.get(p.tobytes(), p) for p in pts])
        ok = inside_image(start, prev.shape)
        out = np.full((n, 2), np.nan, np.float32)
        status = np.full(n, TrackStatus.INVALID, np.uint8)
        if ok.any():
            moved, visible = self.truth.gt_tracks(
                start[ok].astype(np.float64), prev.index, cur.index - prev.index
            )
            noisy = moved + self._rng.normal(0.0, self.noise_px, moved.shape)
            idx = np.flatnonzero(ok)
            out[idx] = noisy
            status[idx] = np.where(visible, TrackStatus.TRACKED, TrackStatus.OCCLUDED)
            status[idx[visible & ~inside_image(noisy, cur.shape)]] = TrackStatus.OCCLUDED
            self._true[cur.index] = {
                q.tobytes(): m.astype(np.float32) for q, m in zip(out[idx], moved, strict=True)
            }
        for old in [k for k in self._true if k < cur.index - 64]:  # anchors are younger
            del self._true[old]
        confidence = (status == TrackStatus.TRACKED).astype(np.float32)
        return TrackOutput(out, status, confidence)


class CorrectedTracker:
    """``tracker`` with its TRACKED positions replaced by the true ones where ``correct`` says.

    ``correct``: ``"all"`` (every visible tracked point), ``"wrong"`` (only points more than
    ``wrong_px`` px off: its wrong matches are corrected, its small errors stay) or
    ``"small"`` (only points within ``wrong_px``: its wrong matches stay). The true position
    is that of the point the track holds in the first image (which may itself be off), so a
    track that went wrong goes on from where it is. Statuses, confidences and detections
    are the tracker's own. Frames must reach ``prepare`` in sequence order from frame 0.
    """

    border_fallback = False  # the corrections stand in for any help at the edge

    def __init__(self, tracker, sequence: str | Path, correct: str = "all", wrong_px=2.0):
        if correct not in CORRECTIONS:
            raise ValueError(f"correct must be one of {CORRECTIONS}, got {correct!r}")
        if not wrong_px > 0:
            raise ValueError(f"wrong_px must be > 0, got {wrong_px}")
        self.tracker = tracker
        self.name = tracker.name
        self.truth = SequenceGroundTruth(sequence)
        self.correct = correct
        self.wrong_px = float(wrong_px)
        self._next = 0
        self.replaced = 0  # positions replaced so far
        self.tracked = 0  # visible tracked positions seen so far

    def prepare(self, image: np.ndarray):
        if self._next >= len(self.truth):
            raise TrackerInputError(
                f"CorrectedTracker: frame {self._next} is past the {len(self.truth)} frames "
                f"of {self.truth.path}"
            )
        features = self.tracker.prepare(image)
        features.truth_index = self._next
        self._next += 1
        return features

    def detect(self, features, max_points, mask=None, min_distance=8.0):
        return self.tracker.detect(features, max_points, mask, min_distance)

    def track(self, prev, points, cur, predicted=None, guesses=None) -> TrackOutput:
        out = self.tracker.track(prev, points, cur, predicted=predicted, guesses=guesses)
        if not len(out):
            return out
        start = check_points(points).astype(np.float64)
        ok = inside_image(start, prev.shape)
        true = np.full((len(start), 2), np.nan)
        visible = np.zeros(len(start), bool)
        if ok.any():
            gap = cur.truth_index - prev.truth_index
            true[ok], visible[ok] = self.truth.gt_tracks(start[ok], prev.truth_index, gap)
        use = visible & (out.status == TrackStatus.TRACKED)
        self.tracked += int(use.sum())
        with np.errstate(invalid="ignore"):
            error = np.linalg.norm(out.points - true, axis=1)
        if self.correct == "wrong":
            use &= error > self.wrong_px
        elif self.correct == "small":
            use &= error <= self.wrong_px
        points_out = out.points.copy()
        points_out[use] = true[use]
        self.replaced += int(use.sum())
        return TrackOutput(points_out.astype(np.float32), out.status, out.confidence)
