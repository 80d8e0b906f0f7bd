"""Errors raised by the trackers."""


class TrackerError(Exception):
    """Base class of every error the tracker package raises on purpose."""


class CheckpointError(TrackerError, ValueError):
    """A checkpoint file is missing, truncated, or of another architecture."""


class TrackerInputError(TrackerError, ValueError):
    """Images or points handed to a tracker have the wrong shape or type."""
