"""The tracker interface shared by the learned tracker and the KLT baseline.

Points are ``float32 (N, 2)`` pixel coordinates (x right, y down, pixel centres at
integer coordinates). Images are grey ``uint8 (H, W)``.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from tracker.errors import TrackerInputError


class TrackStatus(enum.IntEnum):
    """Outcome of tracking one point."""

    TRACKED = 0
    OCCLUDED = 1  # argmax was the OCL token (or the point left the image)
    LOW_CONFIDENCE = 2  # max probability below threshold
    FB_FAILED = 3  # forward-backward check failed
    INVALID = 4  # NaN / inf input point, or outside image 1


@dataclass
class TrackOutput:
    """Per-point result of `Tracker.track`."""

    points: np.ndarray  # (N, 2) float32 predicted positions in image 2
    status: np.ndarray  # (N,) uint8 TrackStatus
    confidence: np.ndarray  # (N,) float32 in [0, 1]

    @classmethod
    def empty(cls) -> TrackOutput:
        """The output for no points."""
        return cls(
            points=np.zeros((0, 2), np.float32),
            status=np.zeros((0,), np.uint8),
            confidence=np.zeros((0,), np.float32),
        )

    def __len__(self) -> int:
        return len(self.points)

    @property
    def tracked(self) -> np.ndarray:
        """Boolean mask of points with status TRACKED."""
        return self.status == TrackStatus.TRACKED


@dataclass
class Detections:
    """Keypoints found by `Tracker.detect`, strongest first."""

    points: np.ndarray  # (M, 2) float32
    scores: np.ndarray  # (M,) float32, descending

    @classmethod
    def empty(cls) -> Detections:
        """No detections."""
        return cls(np.zeros((0, 2), np.float32), np.zeros((0,), np.float32))

    def __len__(self) -> int:
        return len(self.points)


class FrameFeatures(Protocol):
    """What every tracker's per-frame features offer (the rest is private)."""

    image: np.ndarray  # grey uint8 (H, W)
    shape: tuple[int, int]  # (H, W)


class Tracker(abc.ABC):
    """Tracks points from one frame into the next; detects new keypoints."""

    name: str = "tracker"
    # weak near the image edge: the front-end moves its tracks there by KLT instead
    # (FrontendConfig.border_band)
    border_fallback: bool = False

    @abc.abstractmethod
    def prepare(self, image: np.ndarray) -> FrameFeatures:
        """Compute everything needed per frame once (backbone pass / image pyramid)."""

    @abc.abstractmethod
    def track(
        self,
        prev: FrameFeatures,
        points: np.ndarray,
        cur: FrameFeatures,
        predicted: np.ndarray | None = None,
        guesses: np.ndarray | None = None,
    ) -> TrackOutput:
        """Predict where ``points`` of ``prev`` land in ``cur``.

        ``predicted``: an optional motion prior, (N, 2) expected positions in ``cur`` (a NaN
        row: none for that point). The learned tracker searches near it, KLT starts there.
        ``guesses``: optional (N, 2) second candidates in ``cur`` (NaN: none). A tracker that
        can score a match (the learned tracker's polish) also starts from each guess and keeps
        the better-matching position; the others ignore them.
        """

    @abc.abstractmethod
    def detect(
        self,
        features: FrameFeatures,
        max_points: int,
        mask: np.ndarray | None = None,
        min_distance: float = 8.0,
    ) -> Detections:
        """Find up to ``max_points`` keypoints where ``mask`` is nonzero, ``min_distance`` apart."""


# --------------------------------------------------------------------------- input checks


ConfigT = TypeVar("ConfigT")


def with_overrides(config: ConfigT, overrides: dict) -> ConfigT:
    """A copy of a config dataclass with keyword overrides (TrackerInputError on a typo)."""
    for key in overrides:
        if not hasattr(config, key):
            raise TrackerInputError(f"{type(config).__name__} has no field {key!r}")
    return dataclasses.replace(config, **overrides)


def check_image(image: np.ndarray, argument: str = "image") -> np.ndarray:
    """Return ``image`` as a contiguous grey uint8 (H, W) array or raise TrackerInputError."""
    if not isinstance(image, np.ndarray):
        raise TrackerInputError(
            f"{argument}: expected a numpy array, got {type(image).__name__}; "
            "pass a grey uint8 (H, W) image"
        )
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise TrackerInputError(
            f"{argument}: expected a grey (H, W) image, got shape {image.shape}; "
            "convert colour images with cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)"
        )
    if image.dtype != np.uint8:
        raise TrackerInputError(
            f"{argument}: expected dtype uint8, got {image.dtype}; "
            "scale to 0..255 and cast with .astype(np.uint8)"
        )
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise TrackerInputError(f"{argument}: image {image.shape} is too small (min 8x8)")
    return np.ascontiguousarray(image)


def check_points(points: np.ndarray, argument: str = "points") -> np.ndarray:
    """Return ``points`` as float32 (N, 2) or raise TrackerInputError (NaN is allowed here)."""
    try:
        pts = np.asarray(points, dtype=np.float32)
    except (TypeError, ValueError) as exc:
        raise TrackerInputError(f"{argument}: cannot convert to float32 array ({exc})") from None
    if pts.size == 0:
        return np.zeros((0, 2), np.float32)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise TrackerInputError(
            f"{argument}: expected shape (N, 2), got {pts.shape}; pass pixel (x, y) rows"
        )
    return np.ascontiguousarray(pts)


def check_prediction(
    predicted: np.ndarray | None, n: int, argument: str = "predicted"
) -> np.ndarray | None:
    """Return per-point positions (a motion prior, guesses) as float32 (n, 2) or None;
    TrackerInputError on a bad shape."""
    if predicted is None:
        return None
    pred = check_points(predicted, argument)
    if pred.shape != (n, 2):
        raise TrackerInputError(
            f"{argument}: expected shape ({n}, 2), one row per point, got {pred.shape}"
        )
    return pred


def check_mask(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Return ``mask`` as uint8 (H, W) or None; raise TrackerInputError on a wrong shape."""
    if mask is None:
        return None
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise TrackerInputError(
            f"mask: expected shape {tuple(shape)} (the image's), got {mask.shape}"
        )
    return (mask != 0).astype(np.uint8)


def inside_image(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Boolean mask of finite points within the image (pixel centres -0.5 .. W-0.5)."""
    h, w = shape
    finite = np.isfinite(points).all(axis=1)
    with np.errstate(invalid="ignore"):
        x, y = points[:, 0], points[:, 1]
        ok = (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
    return finite & ok


def edge_distance(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Distance (px) of each point (N, 2) to the nearest image edge (pixel centres 0 .. W-1);
    negative outside the image, NaN for a non-finite point."""
    h, w = shape
    x, y = points[:, 0], points[:, 1]
    return np.minimum(np.minimum(x, y), np.minimum(w - 1 - x, h - 1 - y))


def select_spread(
    points: np.ndarray,
    scores: np.ndarray,
    max_points: int,
    min_distance: float,
    shape: tuple[int, int],
    mask: np.ndarray | None = None,
) -> Detections:
    """Greedy strongest-first selection with a minimum distance and an even spread.

    Candidates are visited by descending score; one is kept when it lies in the mask and
    no kept point is closer than ``min_distance``. For an even spread, the image is cut
    into a grid of buckets sized so that ``max_points`` points fill it; the first pass
    takes at most one point per bucket, a second pass fills up with the rest.
    """
    if max_points <= 0 or len(points) == 0:
        return Detections.empty()
    order = np.argsort(-scores, kind="stable")
    points, scores = points[order], scores[order]
    h, w = shape
    if mask is not None:
        xi = np.clip(np.round(points[:, 0]).astype(int), 0, w - 1)
        yi = np.clip(np.round(points[:, 1]).astype(int), 0, h - 1)
        keep = mask[yi, xi] != 0
        points, scores = points[keep], scores[keep]
    if len(points) == 0:
        return Detections.empty()

    points, scores = points[: max(8 * max_points, 4096)], scores[: max(8 * max_points, 4096)]

    r = max(float(min_distance), 0.0)
    cell = max(r, 1.0)
    occupied: dict[tuple[int, int], list[int]] = {}
    chosen: list[int] = []
    used = np.zeros(len(points), bool)

    def far_enough(i: int) -> bool:
        if r <= 0:
            return True
        x, y = points[i]
        gx, gy = int(x // cell), int(y // cell)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in occupied.get((gx + dx, gy + dy), ()):
                    if (x - points[j, 0]) ** 2 + (y - points[j, 1]) ** 2 < r * r:
                        return False
        return True

    # First pass: the strongest candidate of each spread bucket; second pass: the rest.
    bucket = max(np.sqrt(h * w / max_points), 1.0)
    bx = (points[:, 0] // bucket).astype(np.int64)
    by = (points[:, 1] // bucket).astype(np.int64)
    _, first = np.unique(by * (w + 1) + bx, return_index=True)
    first_pass = np.sort(first)
    for candidates in (first_pass, range(len(points))):
        for i in candidates:
            if len(chosen) >= max_points:
                break
            if used[i] or not far_enough(i):
                continue
            chosen.append(int(i))
            used[i] = True
            key = (int(points[i, 0] // cell), int(points[i, 1] // cell))
            occupied.setdefault(key, []).append(int(i))
    idx = np.sort(np.array(chosen, dtype=np.int64))  # candidates are sorted by score
    return Detections(points=points[idx].astype(np.float32), scores=scores[idx].astype(np.float32))
