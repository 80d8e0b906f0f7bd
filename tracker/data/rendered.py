"""Pairs from the textured-room renderer (``vo_front.synthetic``), with true depth occlusions."""

from __future__ import annotations

from tracker.data.config import PairConfig
from tracker.data.photos import DataError


class RenderedMaker:
    """Not available yet: the renderer's in-memory pair API has not landed."""

    def __init__(self, config: PairConfig, split: str) -> None:
        raise DataError(
            'make_pair_dataset("rendered", ...) is not available: the renderer '
            "vo_front.synthetic has no in-memory pair API yet. Use kind 'homography' or "
            "'primitives'."
        )
