"""A pair cache on disk: make slow pairs (rendered video) once, train on them many times.

    python -m tracker.data cache --kind rendered --count 6000 --size 192 192 --out runs/cache/r

The cache is a folder of ``shard_NNNNN.npz`` files (``shard_size`` consecutive samples of
``make_pair_dataset(kind, split, config, seed)``) and a ``cache.json`` describing them. A
shard is written to a temporary name and renamed, so an interrupted run resumes where it
stopped; the same arguments always give the same bytes, whatever the number of jobs.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from torch.utils.data import IterableDataset, get_worker_info

from tracker.data.config import PairConfig
from tracker.data.dataset import to_torch
from tracker.data.photos import DataError

META = "cache.json"
FIELDS = ("image1", "image2", "points1", "points2", "visible")


def _describe(kind: str, split: str, config: PairConfig, seed: int, shard_size: int) -> dict:
    conf = asdict(config)
    conf.pop("num_samples")
    return {"kind": kind, "split": split, "seed": int(seed), "shard_size": shard_size, **conf}


def _shard_path(folder: Path, index: int) -> Path:
    return folder / f"shard_{index:05d}.npz"


def _write_shard(job: tuple) -> Path:
    from tracker.data.pairs import make_pair_dataset

    kind, split, config, seed, index, lo, hi, folder = job
    ds = make_pair_dataset(kind, split, config, seed=seed)
    samples = [ds.sample_numpy(i) for i in range(lo, hi)]
    arrays = {name: np.stack([s[name] for s in samples]) for name in FIELDS}
    path = _shard_path(folder, index)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path


def write_cache(
    kind: str,
    split: str,
    config: PairConfig,
    seed: int,
    count: int,
    out: str | Path,
    shard_size: int = 250,
    jobs: int = 1,
    progress: bool = True,
) -> Path:
    """Write (or complete) the cache of the first ``count`` samples; returns the folder."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = json.loads(json.dumps(_describe(kind, split, config, seed, shard_size)))
    meta_path = out / META
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        old.pop("count", None)
        if old != meta:
            diff = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
            raise DataError(f"{out}: holds a cache made with other settings ({', '.join(diff)}).")
    meta_path.write_text(json.dumps({**meta, "count": int(count)}, indent=2))
    shards = math.ceil(count / shard_size)
    todo = [
        (kind, split, config, seed, i, i * shard_size, min(count, (i + 1) * shard_size), out)
        for i in range(shards)
        if not _shard_path(out, i).exists()
    ]
    if jobs > 1 and len(todo) > 1:
        with get_context("spawn").Pool(jobs) as pool:
            for n, path in enumerate(pool.imap_unordered(_write_shard, todo), 1):
                if progress:
                    print(f"{path.name} ({n}/{len(todo)})", flush=True)
    else:
        for n, job in enumerate(todo, 1):
            path = _write_shard(job)
            if progress:
                print(f"{path.name} ({n}/{len(todo)})", flush=True)
    return out


class CachedPairs(IterableDataset):
    """The samples of a cache folder, in a fresh order each epoch (endless stream).

    Like `PairDataset`, the stream depends only on (seed, epoch) and is dealt out over ranks
    and DataLoader workers.
    """

    def __init__(self, folder: str | Path, config: PairConfig, seed: int = 0) -> None:
        super().__init__()
        self.folder, self.seed, self.epoch = Path(folder), int(seed), 0
        meta_path = self.folder / META
        if not meta_path.is_file():
            raise DataError(
                f"{self.folder}: not a pair cache (no {META}); write one with "
                "`python -m tracker.data cache`."
            )
        self.meta = json.loads(meta_path.read_text())
        for key in ("height", "width", "num_points"):
            if self.meta.get(key) != getattr(config, key):
                raise DataError(
                    f"{self.folder}: cache has {key}={self.meta.get(key)}, the run asks for "
                    f"{getattr(config, key)}; write a cache at the run's size."
                )
        n = math.ceil(self.meta["count"] / self.meta["shard_size"])
        self.shards = [_shard_path(self.folder, i) for i in range(n)]
        missing = [p.name for p in self.shards if not p.is_file()]
        if missing:
            raise DataError(
                f"{self.folder}: {len(missing)} shards missing (first {missing[0]}); "
                "rerun the cache command to complete it."
            )
        self._arrays: dict[str, np.ndarray] | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return int(self.meta["count"])

    def arrays(self) -> dict[str, np.ndarray]:
        if self._arrays is None:
            parts: dict[str, list] = {name: [] for name in FIELDS}
            for path in self.shards:
                try:
                    with np.load(path) as z:
                        for name in FIELDS:
                            parts[name].append(z[name])
                except (OSError, ValueError, KeyError) as exc:
                    raise DataError(f"{path}: unreadable cache shard ({exc})") from None
            self._arrays = {name: np.concatenate(v) for name, v in parts.items()}
        return self._arrays

    def __iter__(self) -> Iterator[dict]:
        arrays = self.arrays()
        info = get_worker_info()
        workers, worker = (1, 0) if info is None else (info.num_workers, info.id)
        rank = int(os.environ.get("RANK", "0"))
        world = int(os.environ.get("WORLD_SIZE", "1"))
        stride, offset = workers * world, rank * workers + worker
        epoch = self.epoch
        while True:
            order = np.random.default_rng([self.seed, epoch, 77]).permutation(len(self))
            for i in order[offset::stride]:
                yield to_torch({name: arrays[name][i] for name in FIELDS})
            epoch += 1
