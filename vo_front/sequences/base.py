"""The ``Frame`` and ``Sequence`` types every reader returns, and image decoding."""

from __future__ import annotations

import abc
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from geometry.camera import Camera
from geometry.trajectory import Trajectory
from vo_front.errors import SequenceError

__all__ = ["Frame", "ImageSequence", "Sequence", "decode_image", "to_grey"]


@dataclass
class Frame:
    """One frame: ``image`` is grey uint8 (H, W), or BGR uint8 (H, W, 3) when read in colour."""

    index: int
    timestamp: float
    image: np.ndarray
    path: Path
    gt_pose: np.ndarray | None = None  # 4x4 world_T_camera, or None without ground truth


def _to_uint8(img: np.ndarray, path: Path) -> np.ndarray:
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        # Full 16-bit range onto 8 bit (value / 257, rounded).
        return ((img.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    raise SequenceError(
        f"image {path} has pixel type {img.dtype}; only 8-bit and 16-bit images are "
        "supported, convert it to 8-bit PNG"
    )


def to_grey(img: np.ndarray) -> np.ndarray:
    """uint8 image with 1, 3 (BGR) or 4 (BGRA) channels -> grey (H, W)."""
    if img.ndim == 2:
        return img
    if img.shape[2] == 1:
        return img[:, :, 0]
    if img.shape[2] == 4:
        img = img[:, :, :3]
    return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2GRAY)


def to_bgr(img: np.ndarray) -> np.ndarray:
    """uint8 image with 1, 3 or 4 channels -> BGR (H, W, 3)."""
    if img.ndim == 2 or img.shape[2] == 1:
        return cv2.cvtColor(img.reshape(img.shape[:2]), cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return np.ascontiguousarray(img[:, :, :3])
    return img


def _looks_truncated(data: bytes, suffix: str) -> bool:
    tail = data.rstrip(b"\x00")
    if suffix == ".png":
        return len(tail) < 12 or tail[-8:-4] != b"IEND"
    if suffix in (".jpg", ".jpeg"):
        return not tail.endswith(b"\xff\xd9")
    return False


def decode_image(path: Path, color: bool = False) -> np.ndarray:
    """Read an image file as grey uint8 (H, W) or BGR uint8 (H, W, 3).

    16-bit images are scaled to 8 bit, an alpha channel is dropped. Missing,
    empty, truncated or undecodable files raise SequenceError naming the file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise SequenceError(f"image {path} does not exist; restore it or remove it") from None
    except OSError as e:
        raise SequenceError(f"cannot read image {path}: {e.strerror}; check permissions") from None
    if not data:
        raise SequenceError(f"image {path} is an empty (zero-byte) file; restore or remove it")
    if _looks_truncated(data, path.suffix.lower()):
        raise SequenceError(f"image {path} is truncated (incomplete file); restore or remove it")
    try:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as e:  # e.g. a header claiming more pixels than OpenCV allows
        m = re.search(r"error: \([^)]*\) (.+?)(?: in function|$)", str(e))
        reason = f" (OpenCV: {m.group(1)[:100]})" if m else ""
        raise SequenceError(
            f"image {path} could not be decoded{reason}; restore or remove it"
        ) from None
    if img is None or img.size == 0:
        raise SequenceError(
            f"image {path} could not be decoded (corrupt or not an image); restore or remove it"
        )
    img = _to_uint8(img, path)
    return to_bgr(img) if color else to_grey(img)


class Sequence(abc.ABC):
    """A lazily read monocular sequence: camera, per-frame timestamps, optional ground truth.

    ``len(seq)`` frames; ``for frame in seq`` reads one grey image at a time;
    ``seq.read(i, color=True)`` reads frame i in colour (BGR); ``seq[i]`` is
    ``seq.read(i)``. ``ground_truth`` has exactly one pose per frame, or is None.
    """

    layout: str = ""

    def __init__(
        self,
        name: str,
        root: Path,
        camera: Camera,
        timestamps: np.ndarray,
        ground_truth: Trajectory | None = None,
    ) -> None:
        self.name = name
        self.root = Path(root)
        self.camera = camera
        self.timestamps = np.asarray(timestamps, dtype=np.float64)
        if ground_truth is not None and len(ground_truth) != len(self.timestamps):
            raise ValueError("ground truth must hold one pose per frame")
        self.ground_truth = ground_truth

    @abc.abstractmethod
    def _read_image(self, i: int, color: bool) -> np.ndarray:
        """Decoded uint8 image of frame i (grey or BGR)."""

    @abc.abstractmethod
    def frame_path(self, i: int) -> Path:
        """The file frame i comes from (the video file for videos)."""

    def __len__(self) -> int:
        return len(self.timestamps)

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"frame index must be an integer, got {type(i).__name__}")
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range for sequence {self.name!r} of {n} frames")
        return int(i) % n

    def read(self, i: int, color: bool = False) -> Frame:
        """Frame i; its image is grey uint8, or BGR uint8 with ``color=True``."""
        i = self._index(i)
        img = self._read_image(i, color)
        h, w = img.shape[:2]
        if (w, h) != self.camera.size:
            raise SequenceError(
                f"image {self.frame_path(i)} is {w}x{h} but the sequence's camera (and its "
                f"first frame) is {self.camera.width}x{self.camera.height}; all frames must "
                "have the same size"
            )
        gt = None if self.ground_truth is None else self.ground_truth.poses[i].copy()
        return Frame(i, float(self.timestamps[i]), img, self.frame_path(i), gt)

    def __getitem__(self, i: int) -> Frame:
        return self.read(i)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.read(i)

    def close(self) -> None:  # noqa: B027 (optional hook, most readers hold no files)
        """Release open files (videos); reading again reopens them."""

    def __enter__(self) -> Sequence:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        gt = "with" if self.ground_truth is not None else "without"
        return (
            f"{type(self).__name__}({self.name!r}, {len(self)} frames, "
            f"{self.camera.width}x{self.camera.height}, {gt} ground truth)"
        )


class ImageSequence(Sequence):
    """A sequence of image files, one per frame."""

    def __init__(
        self,
        name: str,
        root: Path,
        camera: Camera,
        paths: list[Path],
        timestamps: np.ndarray,
        ground_truth: Trajectory | None = None,
        layout: str = "folder",
    ) -> None:
        if len(paths) != len(timestamps):
            raise ValueError("one timestamp per image is required")
        super().__init__(name, root, camera, timestamps, ground_truth)
        self.paths = [Path(p) for p in paths]
        self.layout = layout

    def _read_image(self, i: int, color: bool) -> np.ndarray:
        return decode_image(self.paths[i], color)

    def frame_path(self, i: int) -> Path:
        return self.paths[self._index(i)]
