"""Create trackers by name: ``create_tracker("klt")``, ``create_tracker("transformer")``."""

from __future__ import annotations

from collections.abc import Callable

from tracker.base import Tracker
from tracker.errors import TrackerInputError


def _klt(**config) -> Tracker:
    from tracker.klt import KLTTracker

    return KLTTracker(**config)


def _transformer(**config) -> Tracker:
    from tracker.learned import LearnedTracker

    return LearnedTracker(**config)


TRACKERS: dict[str, Callable[..., Tracker]] = {"klt": _klt, "transformer": _transformer}


def available_trackers() -> list[str]:
    """Names accepted by `create_tracker`."""
    return sorted(TRACKERS)


def create_tracker(name: str, **config) -> Tracker:
    """Build the tracker called ``name``; keyword arguments override its config fields.

    A ``config=`` keyword may also pass a ready config dataclass.
    """
    try:
        factory = TRACKERS[name]
    except KeyError:
        raise TrackerInputError(
            f"unknown tracker {name!r}; choose one of {', '.join(available_trackers())}"
        ) from None
    return factory(**config)
