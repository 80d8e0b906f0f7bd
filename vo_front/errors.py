"""The exceptions vo_front raises on purpose. Each names the file and the fix.

The tracker's and the renderer's own errors are re-exported: every error imports from here.
"""

from synthetic.errors import SyntheticConfigError, SyntheticError, SyntheticFileError
from tracker.errors import CheckpointError, TrackerError, TrackerInputError


class VoFrontError(Exception):
    """Base class of every error vo_front raises on purpose."""


class SequenceError(VoFrontError, ValueError):
    """A sequence path, image file or timestamp list is missing or malformed."""


class CalibrationError(VoFrontError, ValueError):
    """A camera.yaml (or calib.txt / sensor.yaml) is missing or malformed."""


class GroundTruthError(VoFrontError, ValueError):
    """A ground-truth file is malformed or does not cover the frames."""


__all__ = [
    "CalibrationError",
    "CheckpointError",
    "GroundTruthError",
    "SequenceError",
    "SyntheticConfigError",
    "SyntheticError",
    "SyntheticFileError",
    "TrackerError",
    "TrackerInputError",
    "VoFrontError",
]
