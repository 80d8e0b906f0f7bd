"""Keypoint trackers: the learned transformer tracker and the KLT baseline.

>>> from tracker import create_tracker
>>> trk = create_tracker("transformer")          # or "klt"
>>> a, b = trk.prepare(img1), trk.prepare(img2)  # grey uint8 (H, W)
>>> out = trk.track(a, points, b)                # TrackOutput(points, status, confidence)
"""

from tracker.base import Detections, Tracker, TrackOutput, TrackStatus
from tracker.errors import CheckpointError, TrackerError, TrackerInputError
from tracker.registry import available_trackers, create_tracker

__all__ = [
    "CheckpointError",
    "Detections",
    "TrackOutput",
    "TrackStatus",
    "Tracker",
    "TrackerError",
    "TrackerInputError",
    "available_trackers",
    "create_tracker",
]
