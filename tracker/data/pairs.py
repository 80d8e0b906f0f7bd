"""``make_pair_dataset``: the pair kinds and the makers behind them."""

from __future__ import annotations

import numpy as np

from tracker.data.config import PairConfig
from tracker.data.dataset import NumpySample, PairDataset
from tracker.data.homography import get_level, homography_pair
from tracker.data.photos import SPLITS, DataError, PhotoCache, split_photos
from tracker.data.primitives import PrimitivesMaker
from tracker.data.rendered import RenderedMaker
from tracker.data.sample import finish_sample

KINDS = ("homography", "primitives", "rendered")


class HomographyMaker:
    """Random photo of the split, random level, random homography, optional occluder."""

    def __init__(self, photos: PhotoCache, config: PairConfig) -> None:
        self.photos, self.config = photos, config
        self.levels = [get_level(name) for name in config.levels]

    def __call__(
        self, rng: np.random.Generator, key: int = 0, attempt: int = 0
    ) -> NumpySample | None:
        cfg = self.config
        n = len(self.photos)
        index = int(rng.integers(n))
        photo = self.photos[index]
        level = self.levels[int(rng.integers(len(self.levels)))]
        occluder = None
        if cfg.include_occluded and rng.random() < cfg.occluder_probability:
            other = (index + 1 + int(rng.integers(n - 1))) % n if n > 1 else index
            occluder = self.photos[other]  # another photo than image 1's where possible
        pair = homography_pair(
            rng,
            photo,
            cfg.width,
            cfg.height,
            level,
            photo_scale=cfg.photo_scale,
            jitter=cfg.jitter,
            occluder_source=occluder,
            occluder_area=cfg.occluder_area,
            margin=cfg.margin,
        )
        return finish_sample(rng, pair, cfg)


def make_pair_dataset(
    kind: str, split: str, config: PairConfig | None = None, seed: int = 0
) -> PairDataset:
    """A torch IterableDataset of training pairs (see docs/ARCHITECTURE.md, tracker.data).

    kind: "homography" | "primitives" | "rendered"; split: "train" | "val".
    """
    config = config if config is not None else PairConfig()
    config.validate()
    if kind not in KINDS:
        raise DataError(f"unknown pair kind {kind!r}; use one of {list(KINDS)}.")
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; use one of {sorted(SPLITS)}.")
    if kind == "homography":
        maker = HomographyMaker(PhotoCache(split_photos(split, config.data_root)), config)
    elif kind == "primitives":
        maker = PrimitivesMaker(config)
    else:
        maker = RenderedMaker(config, split, seed)
    return PairDataset(kind, split, config, seed, maker)
