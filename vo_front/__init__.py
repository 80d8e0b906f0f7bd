"""vo_front: a monocular visual-odometry front-end around a learned keypoint tracker.

    from vo_front import Frontend, VOConfig, open_sequence

    seq = open_sequence("path/to/sequence")
    config = VOConfig().override(["tracker.name=klt"])  # or VOConfig.load("run.yaml")
    fe = Frontend(seq.camera, config)
    for frame in seq:
        result = fe.process(frame.image, frame.timestamp)
        result.tracks.ids, result.tracks.pixels, result.tracks.normalized, result.pose

The public names are imported on first use, so ``import vo_front.errors`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"  # the one place of the version (pyproject.toml reads it)

_EXPORTS = {
    "open_sequence": "vo_front.sequences",
    "Frontend": "vo_front.frontend",
    "VOConfig": "vo_front.config",
    "FrontendConfig": "vo_front.config",
    "TrackerConfig": "vo_front.config",
    "ConfigError": "vo_front.config",
    "FrameResult": "vo_front.frontend",
    "Tracks": "vo_front.frontend",
    "EndedTracks": "vo_front.tracks",
    "EndReason": "vo_front.tracks",
    "RedetectConfig": "vo_front.redetect",
    "RerunLogger": "vo_front.rerun_log",
    "VoFrontError": "vo_front.errors",
    "SequenceError": "vo_front.errors",
    "CalibrationError": "vo_front.errors",
    "GroundTruthError": "vo_front.errors",
    "TrackerError": "vo_front.errors",
    "TrackerInputError": "vo_front.errors",
    "CheckpointError": "vo_front.errors",
}

__all__ = [
    "CalibrationError",
    "ConfigError",
    "CheckpointError",
    "EndReason",
    "EndedTracks",
    "FrameResult",
    "Frontend",
    "FrontendConfig",
    "GroundTruthError",
    "RedetectConfig",
    "RerunLogger",
    "SequenceError",
    "TrackerError",
    "TrackerInputError",
    "TrackerConfig",
    "Tracks",
    "VOConfig",
    "VoFrontError",
    "open_sequence",
]

if TYPE_CHECKING:  # pragma: no cover
    from vo_front.config import ConfigError, FrontendConfig, TrackerConfig, VOConfig
    from vo_front.errors import (
        CalibrationError,
        CheckpointError,
        GroundTruthError,
        SequenceError,
        TrackerError,
        TrackerInputError,
        VoFrontError,
    )
    from vo_front.frontend import FrameResult, Frontend, Tracks
    from vo_front.redetect import RedetectConfig
    from vo_front.rerun_log import RerunLogger
    from vo_front.sequences import open_sequence
    from vo_front.tracks import EndedTracks, EndReason


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'vo_front' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*__all__, "__version__"])
