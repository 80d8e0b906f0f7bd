"""Photo folders, the train / val splits and cached grey image loading."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from tracker.errors import TrackerError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".ppm", ".pgm", ".bmp", ".tif", ".tiff")

#: Photo folders (under ``<data>/photos``) of each split. Train and val never share a folder.
SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("coco_train", "bsds_train"),
    "val": ("bsds_val",),
}


class DataError(TrackerError, ValueError):
    """Training / benchmark data is missing, unreadable, or asked for with a bad argument."""


def default_data_root() -> Path:
    """``$VO_FRONT_DATA`` if set, else ``<repo>/../shared/data``."""
    env = os.environ.get("VO_FRONT_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data"


def resolve_data_root(data_root: str | os.PathLike | None = None) -> Path:
    """The data folder (argument, else :func:`default_data_root`); raises if it is absent."""
    root = Path(data_root) if data_root is not None else default_data_root()
    if not (root / "photos").is_dir():
        raise DataError(
            f"photo data not found: {root / 'photos'} does not exist. Pass data_root=<folder "
            "holding photos/> (PairConfig.data_root) or set VO_FRONT_DATA to that folder."
        )
    return root


def list_images(folder: str | os.PathLike) -> list[Path]:
    """Image files directly inside ``folder``, sorted by name; raises if there are none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"image folder {folder} does not exist; pass a folder of photos.")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise DataError(
            f"image folder {folder} holds no images (looked for {', '.join(IMAGE_SUFFIXES)})."
        )
    return paths


def split_photos(split: str, data_root: str | os.PathLike | None = None) -> list[Path]:
    """All photos of ``split`` ("train": coco_train + bsds_train, "val": bsds_val)."""
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; use one of {sorted(SPLITS)}.")
    root = resolve_data_root(data_root)
    paths: list[Path] = []
    for name in SPLITS[split]:
        paths.extend(list_images(root / "photos" / name))
    return paths


def read_grey(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as grey uint8 (H, W); raises :class:`DataError` if unreadable."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None or image.size == 0:
        raise DataError(f"cannot read image {path}: not an image file or corrupted; remove it.")
    return image


class PhotoCache:
    """Lazily decoded grey photos, kept in memory (each worker holds its own copy)."""

    def __init__(self, paths: list[Path]) -> None:
        if not paths:
            raise DataError("no photos given; pass at least one image path.")
        self.paths = list(paths)
        self._images: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> np.ndarray:
        image = self._images.get(index)
        if image is None:
            image = read_grey(self.paths[index])
            self._images[index] = image
        return image
