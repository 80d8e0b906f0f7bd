"""A tracker that reads the answer off a rendered sequence's ground truth.

Running the front-end on it separates the odometry's error from the tracker's: with exact
tracks the odometry alone is measured; with ``noise_px`` it shows how the odometry reacts
to track noise of a known kind and size::

    from vo_front.synthetic.truth_tracker import TruthTracker
    frontend = Frontend(seq.camera, FrontendConfig(tracker="klt", anchored=False),
                        tracker=TruthTracker("seq/", noise_px=0.3, drift=True))

Frames must be passed to ``prepare`` in sequence order, starting at frame 0 (the front-end
does this). New points are Shi-Tomasi corners, as for KLT.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.base import TrackOutput, TrackStatus, check_points, inside_image
from tracker.errors import TrackerInputError
from tracker.klt import KLTFeatures, KLTTracker
from vo_front.synthetic.tracks import SequenceGroundTruth

__all__ = ["TruthTracker"]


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

    def track(self, prev, points, cur, predicted=None) -> TrackOutput:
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
