"""The on-the-fly pair dataset: seeding per sample, worker and rank."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator

import cv2
import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from tracker.data.config import PairConfig
from tracker.data.photos import DataError

#: A sample as numpy: image1/image2 uint8 (H, W), points1/points2 float32 (N, 2), visible bool.
NumpySample = dict[str, np.ndarray]
#: make(rng, key, attempt) -> a sample, or None to ask for a fresh draw (attempt + 1);
#: key = (epoch << 32) + index: neighbouring samples have neighbouring keys.
SampleMaker = Callable[[np.random.Generator, int, int], "NumpySample | None"]

_KIND_CODES = {"homography": 1, "primitives": 2, "rendered": 3}


def to_torch(sample: NumpySample) -> dict[str, torch.Tensor]:
    """The documented torch layout: images float32 (1, H, W) in [0, 1]."""
    out = {
        "image1": torch.from_numpy(sample["image1"].astype(np.float32) / 255.0)[None],
        "image2": torch.from_numpy(sample["image2"].astype(np.float32) / 255.0)[None],
        "points1": torch.from_numpy(np.ascontiguousarray(sample["points1"], np.float32)),
        "points2": torch.from_numpy(np.ascontiguousarray(sample["points2"], np.float32)),
        "visible": torch.from_numpy(np.ascontiguousarray(sample["visible"], bool)),
    }
    return out


class PairDataset(IterableDataset):
    """Pairs generated on the fly. Sample ``i`` depends only on (seed, epoch, kind, i).

    Indices are dealt out over ranks (env ``RANK`` / ``WORLD_SIZE``) and DataLoader workers, so
    no two processes make the same pair and a single-process run sees the same stream as a
    multi-worker one. ``num_samples`` None makes the stream endless.
    """

    def __init__(
        self, kind: str, split: str, config: PairConfig, seed: int, maker: SampleMaker
    ) -> None:
        super().__init__()
        self.kind, self.split, self.config, self.seed = kind, split, config, int(seed)
        self.epoch = 0
        self._maker = maker

    def set_epoch(self, epoch: int) -> None:
        """Draw a different (still deterministic) set of pairs for each epoch."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        if self.config.num_samples is None:
            raise TypeError("endless PairDataset has no length; set PairConfig.num_samples")
        return self.config.num_samples

    def sample_numpy(self, index: int) -> NumpySample:
        """Sample ``index`` as numpy arrays (uint8 images)."""
        split_code = 0 if self.split == "train" else 1
        for attempt in range(50):
            rng = np.random.default_rng(
                [self.seed, self.epoch, _KIND_CODES[self.kind], split_code, int(index), attempt]
            )
            sample = self._maker(rng, (self.epoch << 32) + int(index), attempt)
            if sample is not None:
                return sample
        raise DataError(
            f"{self.kind} pairs: 50 draws in a row had fewer than num_points="
            f"{self.config.num_points} usable points; lower PairConfig.num_points or margin."
        )

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return to_torch(self.sample_numpy(index))

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        workers, worker = (1, 0) if info is None else (info.num_workers, info.id)
        if info is not None:
            cv2.setNumThreads(1)
        rank = int(os.environ.get("RANK", "0"))
        world = int(os.environ.get("WORLD_SIZE", "1"))
        stride = workers * world
        index = rank * workers + worker
        total = self.config.num_samples
        while total is None or index < total:
            yield self[index]
            index += stride
