"""The track table: live tracks with persistent ids, ages and a bounded pixel history.

A track is born when a keypoint is detected (age 1, state ``new``), grows by one each
frame the tracker follows it (state ``tracked``) and ends with a reason (see `EndReason`).
Ids are unique within one table and never reused. The history kept per track is
bounded by ``max_history`` positions, so memory does not grow with the sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EndReason", "EndedTracks", "TrackTable"]


class EndReason:
    """Why a track ended (the strings that appear in `EndedTracks.reason` and tracks.csv)."""

    OCCLUDED = "occluded"  # the tracker chose the OCL token
    LOW_CONFIDENCE = "low_confidence"  # tracker's confidence below its threshold
    FB_FAILED = "fb_failed"  # forward-backward check failed
    INVALID = "invalid"  # NaN / non-finite prediction, or undistortion failed
    LEFT_IMAGE = "left_image"  # the predicted position lies outside the image
    OUTLIER = "outlier"  # rejected by the essential-matrix RANSAC / odometry
    RESET = "reset"  # dropped by a front-end reset (skipped or textureless frame)

    ALL = (OCCLUDED, LOW_CONFIDENCE, FB_FAILED, INVALID, LEFT_IMAGE, OUTLIER, RESET)


@dataclass
class EndedTracks:
    """Tracks that ended in one frame."""

    ids: np.ndarray  # (K,) int64
    pixels: np.ndarray  # (K, 2) float32 last position (the rejected prediction when finite)
    age: np.ndarray  # (K,) int32 frames observed (the track length)
    reason: np.ndarray  # (K,) str, one of EndReason.ALL

    @classmethod
    def empty(cls) -> EndedTracks:
        """A record of no tracks."""
        return cls(
            ids=np.zeros(0, np.int64),
            pixels=np.zeros((0, 2), np.float32),
            age=np.zeros(0, np.int32),
            reason=np.zeros(0, dtype="<U16"),
        )

    def __len__(self) -> int:
        return len(self.ids)

    def count(self, reason: str) -> int:
        """Number of tracks that ended for ``reason``."""
        return int(np.count_nonzero(self.reason == reason))

    @staticmethod
    def concat(parts: list[EndedTracks]) -> EndedTracks:
        """All the ``parts`` in one record, in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return EndedTracks.empty()
        return EndedTracks(
            ids=np.concatenate([p.ids for p in parts]),
            pixels=np.concatenate([p.pixels for p in parts]).astype(np.float32),
            age=np.concatenate([p.age for p in parts]),
            reason=np.concatenate([p.reason for p in parts]).astype("<U16"),
        )


class TrackTable:
    """Live tracks as parallel arrays, plus a ring buffer of recent positions per track.

    Row order is stable: tracks keep their relative order, new tracks are appended.
    """

    def __init__(self, max_history: int = 32) -> None:
        if max_history < 1:
            raise ValueError(f"max_history must be >= 1, got {max_history}")
        self.max_history = int(max_history)
        self._next_id = 0
        self.ids = np.zeros(0, np.int64)
        self.points = np.zeros((0, 2), np.float32)
        self.age = np.zeros(0, np.int32)
        self.velocity = np.zeros((0, 2), np.float32)  # px / frame, last step
        self.confidence = np.zeros(0, np.float32)  # tracker confidence of the last step
        self.anchor = np.zeros((0, 2), np.float32)  # position in the anchor frame, NaN = none
        self.is_new = np.zeros(0, bool)
        # history[:, -1] is the newest position; unfilled slots are NaN.
        self.history = np.full((0, self.max_history, 2), np.nan, np.float32)

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def next_id(self) -> int:
        return self._next_id

    def move(self, points: np.ndarray, confidence: np.ndarray | None = None) -> None:
        """Set the new position of every live track (one frame passed): ages +1, velocity."""
        points = np.asarray(points, np.float32).reshape(-1, 2)
        if len(points) != len(self):
            raise ValueError(f"move: got {len(points)} points for {len(self)} live tracks")
        if confidence is None:
            self.confidence = np.ones(len(self), np.float32)
        else:
            self.confidence = np.asarray(confidence, np.float32).reshape(len(self)).copy()
        self.velocity = points - self.points
        self.points = points.copy()
        self.age = self.age + 1
        self.is_new = np.zeros(len(self), bool)
        self.history = np.roll(self.history, -1, axis=1)
        self.history[:, -1] = points

    def add(self, points: np.ndarray) -> np.ndarray:
        """Start a track at each point (age 1, state new); return their new ids."""
        points = np.asarray(points, np.float32).reshape(-1, 2)
        n = len(points)
        new_ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        hist = np.full((n, self.max_history, 2), np.nan, np.float32)
        hist[:, -1] = points
        self.ids = np.concatenate([self.ids, new_ids])
        self.points = np.concatenate([self.points, points])
        self.age = np.concatenate([self.age, np.ones(n, np.int32)])
        self.velocity = np.concatenate([self.velocity, np.zeros((n, 2), np.float32)])
        self.confidence = np.concatenate([self.confidence, np.ones(n, np.float32)])
        self.anchor = np.concatenate([self.anchor, np.full((n, 2), np.nan, np.float32)])
        self.is_new = np.concatenate([self.is_new, np.ones(n, bool)])
        self.history = np.concatenate([self.history, hist])
        return new_ids

    def end(
        self, mask: np.ndarray, reason: str | np.ndarray, pixels: np.ndarray | None = None
    ) -> EndedTracks:
        """Remove the tracks where ``mask`` is True; return them with ``reason``.

        ``pixels`` (N, 2), optional, gives the position to report per live track (e.g. the
        rejected prediction); by default the last stored position is used.
        """
        mask = np.asarray(mask, bool).reshape(-1)
        if len(mask) != len(self):
            raise ValueError(f"end: mask has {len(mask)} entries for {len(self)} live tracks")
        if not mask.any():
            return EndedTracks.empty()
        where = self.points[mask]
        if pixels is not None:
            cand = np.asarray(pixels, np.float32).reshape(-1, 2)[mask]
            ok = np.isfinite(cand).all(axis=1)
            where = np.where(ok[:, None], cand, where)
        reasons = np.broadcast_to(np.asarray(reason, dtype="<U16"), mask.shape)[mask]
        ended = EndedTracks(
            ids=self.ids[mask].copy(),
            pixels=where.astype(np.float32),
            age=self.age[mask].copy(),
            reason=np.array(reasons, dtype="<U16"),
        )
        keep = ~mask
        self.ids = self.ids[keep]
        self.points = self.points[keep]
        self.age = self.age[keep]
        self.velocity = self.velocity[keep]
        self.confidence = self.confidence[keep]
        self.anchor = self.anchor[keep]
        self.is_new = self.is_new[keep]
        self.history = self.history[keep]
        return ended

    def set_anchor(self) -> None:
        """Make the current frame the anchor: every live track's anchor = its position."""
        self.anchor = self.points.copy()

    def clear(self, reason: str = EndReason.RESET) -> EndedTracks:
        """End every live track."""
        return self.end(np.ones(len(self), bool), reason)

    def tails(self, length: int | None = None) -> list[np.ndarray]:
        """Recent positions per live track (oldest first, at most ``length``), NaNs dropped."""
        length = self.max_history if length is None else max(1, min(length, self.max_history))
        recent = self.history[:, -length:]
        return [t[np.isfinite(t).all(axis=1)] for t in recent]
