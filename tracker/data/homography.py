"""Random homographies, their difficulty levels, photometric jitter and homography pairs.

The levels here are shared by training (``tracker.data``) and the benchmark
(``benchmarks/tracking.py``). A homography maps pixels of image 1 into image 2::

    H = T(c + t) @ R(theta) @ diag(s * a, s / a) @ P(p) @ T(-c)

with ``c`` the image centre, ``t`` a translation (fraction of the image size),
``theta`` a rotation, ``s`` a scale (log-uniform), ``a`` an aspect change and
``P`` a projective term whose last row is ``(px / r, py / r, 1)``, ``r = max(W, H) / 2``,
so ``|px|, |py| <= perspective`` is the largest change of the homogeneous scale at
the image border (0.25: one side of the image shrinks by up to a quarter relative to the centre).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from tracker.data.photos import DataError


@dataclass(frozen=True)
class Photometric:
    """Photometric change, each value drawn uniformly per image.

    Applied to intensities ``x`` in [0, 1] as ``((x ** gamma) - m) * contrast + m + brightness
    + noise`` with ``m`` the mean intensity and Gaussian noise of std ``U(0, noise_std)``.
    """

    brightness: float = 0.0  # additive offset in +-brightness (fraction of full range)
    contrast: tuple[float, float] = (1.0, 1.0)  # multiplicative range about the mean
    gamma: tuple[float, float] = (1.0, 1.0)  # gamma range (log-uniform)
    noise_std: float = 0.0  # largest std of additive Gaussian noise (fraction of full range)

    @property
    def is_identity(self) -> bool:
        return (
            self.brightness == 0.0
            and self.contrast == (1.0, 1.0)
            and self.gamma == (1.0, 1.0)
            and self.noise_std == 0.0
        )


@dataclass(frozen=True)
class HomographyLevel:
    """One difficulty level: ranges of the random homography and image 2's photometric change."""

    name: str
    rotation_deg: float  # rotation drawn in +-rotation_deg
    scale: tuple[float, float]  # isotropic scale range (log-uniform)
    perspective: float  # |px|, |py| <= perspective (see module docstring)
    translation: float  # translation in +-translation * (W, H)
    aspect: float = 0.0  # aspect change a = exp(U(-aspect, aspect))
    photometric: Photometric = field(default_factory=Photometric)  # applied to image 2


EASY = HomographyLevel(
    "easy", rotation_deg=15.0, scale=(0.85, 1.15), perspective=0.1, translation=0.08, aspect=0.05
)
HARD = HomographyLevel(
    "hard", rotation_deg=40.0, scale=(0.7, 1.4), perspective=0.25, translation=0.12, aspect=0.1
)
ILLUMINATION = replace(
    HARD,
    name="illumination",
    photometric=Photometric(brightness=0.25, contrast=(0.5, 1.5), gamma=(0.5, 2.0), noise_std=0.05),
)

#: The difficulty levels by name ("illum" is an alias of "illumination").
LEVELS: dict[str, HomographyLevel] = {
    "easy": EASY,
    "hard": HARD,
    "illumination": ILLUMINATION,
    "illum": ILLUMINATION,
}

#: Mild jitter applied independently to both training images, on top of a level's own.
TRAINING_JITTER = Photometric(
    brightness=0.1, contrast=(0.8, 1.2), gamma=(0.8, 1.25), noise_std=0.02
)


def get_level(level: str | HomographyLevel) -> HomographyLevel:
    """A level by name, or the level itself."""
    if isinstance(level, HomographyLevel):
        return level
    if level not in LEVELS:
        raise DataError(f"unknown homography level {level!r}; use one of {sorted(LEVELS)}.")
    return LEVELS[level]


def sample_homography(
    rng: np.random.Generator, level: str | HomographyLevel, width: int, height: int
) -> np.ndarray:
    """A random 3x3 float64 homography of ``level`` mapping image-1 pixels to image-2 pixels."""
    lv = get_level(level)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    r = max(width, height) / 2.0
    theta = np.deg2rad(rng.uniform(-lv.rotation_deg, lv.rotation_deg))
    s = float(np.exp(rng.uniform(np.log(lv.scale[0]), np.log(lv.scale[1]))))
    a = float(np.exp(rng.uniform(-lv.aspect, lv.aspect))) if lv.aspect > 0 else 1.0
    px, py = rng.uniform(-lv.perspective, lv.perspective, size=2)
    tx = rng.uniform(-lv.translation, lv.translation) * width
    ty = rng.uniform(-lv.translation, lv.translation) * height
    to_centre = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]], np.float64)
    persp = np.array([[1, 0, 0], [0, 1, 0], [px / r, py / r, 1]], np.float64)
    c, sn = np.cos(theta), np.sin(theta)
    rot_scale = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]]) @ np.diag([s * a, s / a, 1.0])
    back = np.array([[1, 0, cx + tx], [0, 1, cy + ty], [0, 0, 1]], np.float64)
    return back @ rot_scale @ persp @ to_centre


def apply_homography(H: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map (N, 2) points by H; returns (points float32 (N, 2), in_front bool (N,)).

    Points whose homogeneous scale is not positive (behind the view) get ``in_front`` False
    and a far-away finite position.
    """
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    hom = pts @ H[:, :2].T + H[:, 2]
    w = hom[:, 2]
    in_front = w > 1e-8
    safe_w = np.where(in_front, w, 1.0)
    out = hom[:, :2] / safe_w[:, None]
    out[~in_front] = -1e4
    out = np.clip(out, -1e4, 1e4)
    return out.astype(np.float32), in_front


def apply_photometric(
    image: np.ndarray, rng: np.random.Generator, photometric: Photometric
) -> np.ndarray:
    """A jittered copy of a grey uint8 image (see :class:`Photometric`)."""
    if photometric.is_identity:
        return image
    levels = np.arange(256, dtype=np.float64) / 255.0
    lo, hi = photometric.gamma
    gamma = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    curve = np.power(levels, gamma)
    hist = np.bincount(image.ravel(), minlength=256)
    mean = float(hist @ curve) / max(image.size, 1)
    contrast = rng.uniform(*photometric.contrast)
    brightness = rng.uniform(-photometric.brightness, photometric.brightness)
    curve = (curve - mean) * contrast + mean + brightness
    if photometric.noise_std <= 0:
        lut = (np.clip(curve, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        return cv2.LUT(image, lut)
    x = curve.astype(np.float32)[image]
    std = rng.uniform(0.0, photometric.noise_std)
    x += rng.standard_normal(x.shape, dtype=np.float32) * np.float32(std)
    return (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def cover_resize(image: np.ndarray, width: int, height: int, scale: float = 1.0) -> np.ndarray:
    """Resize ``image`` by ``scale``, or by more where needed to cover (width, height)."""
    h, w = image.shape[:2]
    factor = max(width / w, height / h, scale)
    new_w = max(width, int(round(w * factor)))
    new_h = max(height, int(round(h * factor)))
    if (new_w, new_h) == (w, h):
        return image
    interp = cv2.INTER_AREA if factor < 1.0 else cv2.INTER_LINEAR
    return cv2.resize(image, (new_w, new_h), interpolation=interp)


def warp_view(source: np.ndarray, offset: tuple[int, int], H: np.ndarray, size: tuple[int, int]):
    """Image 2 of a homography pair whose image 1 is ``source[oy:oy+h, ox:ox+w]``.

    Image 2 at pixel x shows ``source`` at ``offset + H^-1 x``, so content outside image 1 comes
    from the rest of the photo (black beyond it).
    """
    ox, oy = offset
    shift = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]], np.float64)
    dst_to_src = shift @ np.linalg.inv(H)
    return cv2.warpPerspective(
        source,
        dst_to_src,
        size,
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def border_labels(
    points2: np.ndarray, in_front: np.ndarray, width: int, height: int, margin: float
) -> tuple[np.ndarray, np.ndarray]:
    """(inside, ambiguous) for image-2 positions: inside [0, W-1] x [0, H-1]; ambiguous within
    ``margin`` px of that border on either side."""
    x, y = points2[:, 0], points2[:, 1]
    d = np.minimum(np.minimum(x, y), np.minimum(width - 1 - x, height - 1 - y))
    inside = in_front & (d >= 0)
    ambiguous = in_front & (np.abs(d) < margin)
    return inside, ambiguous


def random_polygon_mask(
    rng: np.random.Generator, width: int, height: int, area: tuple[float, float]
) -> np.ndarray:
    """A bool (H, W) mask of one random convex polygon covering about ``area`` of the image."""
    frac = rng.uniform(*area)
    radius = np.sqrt(frac * width * height / np.pi)
    centre = rng.uniform([0, 0], [width - 1, height - 1])
    n = int(rng.integers(4, 9))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = radius * rng.uniform(0.7, 1.3, n)
    aspect = np.exp(rng.uniform(-0.5, 0.5))
    poly = np.stack(
        [centre[0] + radii * np.cos(angles) * aspect, centre[1] + radii * np.sin(angles) / aspect],
        axis=1,
    )
    hull = cv2.convexHull(np.round(poly).astype(np.int32))
    mask = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(mask, hull, 1)
    return mask.astype(bool)


def mask_edge_distance(mask: np.ndarray) -> np.ndarray:
    """float32 (H, W): distance of each pixel to the boundary of a bool mask (either side)."""
    m8 = mask.astype(np.uint8)
    dist_in = cv2.distanceTransform(m8, cv2.DIST_L2, 3)
    dist_out = cv2.distanceTransform(1 - m8, cv2.DIST_L2, 3)
    return np.where(mask, dist_in, dist_out)


def mask_labels(
    mask: np.ndarray, points: np.ndarray, margin: float, edge_distance: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(covered, ambiguous) for points against a bool mask: covered = mask at the rounded point,
    ambiguous = within ``margin`` px of the mask boundary. Points outside the image: False, False.
    ``edge_distance`` is :func:`mask_edge_distance` of the mask, if already computed."""
    h, w = mask.shape
    if edge_distance is None:
        edge_distance = mask_edge_distance(mask)
    ix = np.round(points[:, 0]).astype(np.int64)
    iy = np.round(points[:, 1]).astype(np.int64)
    ok = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
    covered = np.zeros(len(points), bool)
    ambiguous = np.zeros(len(points), bool)
    covered[ok] = mask[iy[ok], ix[ok]]
    ambiguous[ok] = edge_distance[iy[ok], ix[ok]] < margin + 1.0
    return covered, ambiguous


#: label(points1) -> (points2, visible, ambiguous); ambiguous points are left out of samples.
Labeler = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class PairImages:
    """A generated pair before query selection."""

    image1: np.ndarray  # uint8 (H, W)
    image2: np.ndarray  # uint8 (H, W)
    label: Labeler
    H: np.ndarray | None = None  # image 1 -> image 2 where one homography explains the pair
    preferred: np.ndarray | None = None  # (M, 2) points to query first (primitive corners)
    layer: Callable[[np.ndarray], np.ndarray] | None = None  # points1 -> layer id (primitives)


def homography_pair(
    rng: np.random.Generator,
    photo: np.ndarray,
    width: int,
    height: int,
    level: str | HomographyLevel,
    *,
    photo_scale: tuple[float, float] = (1.0, 1.0),
    jitter: Photometric | None = None,
    occluder_source: np.ndarray | None = None,
    occluder_area: tuple[float, float] = (0.05, 0.2),
    margin: float = 4.0,
    H: np.ndarray | None = None,
) -> PairImages:
    """A random crop of ``photo`` (image 1) and its view through a random homography (image 2).

    ``occluder_source`` (another photo), if given, is pasted onto image 2 as a random convex
    patch; points of image 1 that land under it are not visible. ``jitter`` is applied to both
    images independently, the level's photometric change to image 2 only.
    """
    lv = get_level(level)
    if photo.ndim != 2 or photo.dtype != np.uint8:
        raise DataError(f"photo must be grey uint8 (H, W), got {photo.dtype} {photo.shape}.")
    scale = float(np.exp(rng.uniform(np.log(photo_scale[0]), np.log(photo_scale[1]))))
    source = cover_resize(photo, width, height, scale)
    oy = int(rng.integers(0, source.shape[0] - height + 1))
    ox = int(rng.integers(0, source.shape[1] - width + 1))
    image1 = source[oy : oy + height, ox : ox + width]
    if H is None:
        H = sample_homography(rng, lv, width, height)
    image2 = warp_view(source, (ox, oy), H, (width, height))

    occluder = occluder_edges = None
    if occluder_source is not None:
        occluder = random_polygon_mask(rng, width, height, occluder_area)
        occluder_edges = mask_edge_distance(occluder)
        patch_src = cover_resize(occluder_source, width, height, rng.uniform(0.7, 1.5))
        py = int(rng.integers(0, patch_src.shape[0] - height + 1))
        px = int(rng.integers(0, patch_src.shape[1] - width + 1))
        patch = patch_src[py : py + height, px : px + width]
        image2 = image2.copy()
        image2[occluder] = patch[occluder]

    if jitter is not None:
        image1 = apply_photometric(image1, rng, jitter)
        image2 = apply_photometric(image2, rng, jitter)
    image2 = apply_photometric(image2, rng, lv.photometric)

    def label(points1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        points2, in_front = apply_homography(H, points1)
        inside, ambiguous = border_labels(points2, in_front, width, height, margin)
        visible = inside
        if occluder is not None:
            covered, near_edge = mask_labels(occluder, points2, margin, occluder_edges)
            visible = inside & ~covered
            ambiguous = ambiguous | (inside & near_edge)
        return points2, visible, ambiguous

    return PairImages(np.ascontiguousarray(image1), image2, label, H=H)
