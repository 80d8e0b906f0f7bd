"""``finish_sample``: the step every pair maker ends with (queries picked, sample packed)."""

from __future__ import annotations

import numpy as np

from tracker.data.config import PairConfig
from tracker.data.dataset import NumpySample
from tracker.data.homography import PairImages
from tracker.data.keypoints import select_queries

__all__ = ["finish_sample"]


def finish_sample(
    rng: np.random.Generator, pair: PairImages, config: PairConfig
) -> NumpySample | None:
    """Pick the queries of a generated pair and pack the sample (None if too few points)."""
    picked = select_queries(
        rng,
        pair.image1,
        pair.label,
        config.num_points,
        random_fraction=config.random_fraction,
        include_occluded=config.include_occluded,
        preferred=pair.preferred,
    )
    if picked is None:
        return None
    points1, points2, visible = picked
    sample = {
        "image1": pair.image1,
        "image2": pair.image2,
        "points1": points1,
        "points2": points2,
        "visible": visible,
    }
    if pair.H is not None:
        sample["H"] = pair.H.astype(np.float64)
    if pair.layer is not None:
        sample["layer"] = pair.layer(points1).astype(np.int8)
    return sample
