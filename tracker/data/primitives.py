"""The paper's synthetic pairs: geometric primitives on a background and a big cube in front.

The background (stripes, triangles, stars, quadrilaterals, checkerboards, ellipses) moves by
about ``background_shift`` px plus a small homography; a textured 3-D cube in the centre,
seen by a pinhole camera, moves by about ``cube_shift`` px (plus a small rotation), so points
at two depths move differently and background points slip behind the cube. Query points
are the primitives' corners first (as in the paper), then Shi-Tomasi / random points. Every
pixel of image 1 belongs to one layer (background or a cube face), and each layer maps to
image 2 by its own homography: that gives exact positions and visibility for any point.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from tracker.data.config import PairConfig, PrimitivesConfig
from tracker.data.dataset import NumpySample
from tracker.data.homography import (
    PairImages,
    apply_homography,
    apply_photometric,
    border_labels,
    get_level,
    sample_homography,
)
from tracker.data.sample import finish_sample

BACKGROUND = -1  # layer id of the background; cube faces are 0..5


# --------------------------------------------------------------------------- primitives


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def _shape_polygons(rng: np.random.Generator, size: float, centre: np.ndarray) -> list[np.ndarray]:
    """One random primitive as a list of polygons (float (K, 2)), all vertices are corners."""
    kind = rng.choice(
        ["triangle", "star", "quad", "stripes", "checker"], p=[0.25, 0.2, 0.2, 0.2, 0.15]
    )
    angle = rng.uniform(0, 2 * np.pi)
    if kind == "triangle":
        a = np.sort(rng.uniform(0, 2 * np.pi, 3))
        while np.min(np.diff(np.r_[a, a[0] + 2 * np.pi])) < 0.7:
            a = np.sort(rng.uniform(0, 2 * np.pi, 3))
        polys = [np.stack([np.cos(a), np.sin(a)], 1) * size * rng.uniform(0.6, 1.0, (3, 1))]
    elif kind == "star":
        n = int(rng.integers(4, 8))
        a = np.arange(2 * n) * np.pi / n
        r = np.where(np.arange(2 * n) % 2 == 0, size, size * rng.uniform(0.35, 0.55))
        polys = [np.stack([np.cos(a) * r, np.sin(a) * r], 1)]
    elif kind == "quad":
        a = np.sort(rng.uniform(0, 2 * np.pi, 4))
        polys = [np.stack([np.cos(a), np.sin(a)], 1) * size * rng.uniform(0.6, 1.0, (4, 1))]
    elif kind == "stripes":
        n = int(rng.integers(3, 7))
        period = size * 2 / n
        width = period * rng.uniform(0.3, 0.6)
        length = size * rng.uniform(1.2, 2.0)
        polys = []
        for i in range(n):
            x0 = -size + i * period
            polys.append(
                np.array(
                    [
                        [x0, -length / 2],
                        [x0 + width, -length / 2],
                        [x0 + width, length / 2],
                        [x0, length / 2],
                    ]
                )
            )
    else:  # checkerboard
        n = int(rng.integers(2, 5))
        cell = 2 * size / n
        polys = []
        for i in range(n):
            for j in range(n):
                if (i + j) % 2 == 0:
                    x0, y0 = -size + i * cell, -size + j * cell
                    polys.append(
                        np.array(
                            [[x0, y0], [x0 + cell, y0], [x0 + cell, y0 + cell], [x0, y0 + cell]]
                        )
                    )
    R = _rotation(angle)
    return [p @ R.T + centre for p in polys]


def draw_primitives(
    rng: np.random.Generator,
    height: int,
    width: int,
    num_shapes: int,
    size_range: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """A grey uint8 canvas full of primitives and its still-visible corners, float32 (M, 2)."""
    base = rng.uniform(40, 215)
    gx, gy = rng.uniform(-40, 40, 2)
    ramp = np.add.outer(np.linspace(0, gy, height), np.linspace(0, gx, width)) + base
    canvas = np.clip(ramp, 0, 255).astype(np.uint8)
    ids = np.zeros((height, width), np.float32)  # id of the last shape drawn at each pixel
    corners: list[np.ndarray] = []
    corner_ids: list[np.ndarray] = []
    shift = 4  # fixed-point bits for sub-pixel polygon vertices
    for k in range(1, num_shapes + 1):
        size = rng.uniform(*size_range)
        centre = rng.uniform([-size / 2, -size / 2], [width + size / 2, height + size / 2])
        if rng.random() < 0.12:  # a corner-free ellipse for texture
            axes = (int(size), int(size * rng.uniform(0.3, 1.0)))
            colour = int(rng.integers(0, 256))
            ang = float(rng.uniform(0, 180))
            c = (int(centre[0]), int(centre[1]))
            cv2.ellipse(canvas, c, axes, ang, 0, 360, colour, -1, cv2.LINE_AA)
            cv2.ellipse(ids, c, axes, ang, 0, 360, float(k), -1)
            continue
        cx = min(max(int(centre[0]), 0), width - 1)
        cy = min(max(int(centre[1]), 0), height - 1)
        under = float(canvas[cy, cx])
        colour = rng.uniform(0, 255)
        if abs(colour - under) < 50:  # keep the shape visible against what lies under it
            colour = (under + 128) % 256
        polys = _shape_polygons(rng, size, centre)
        fixed = [np.round(poly * (1 << shift)).astype(np.int32) for poly in polys]
        cv2.fillPoly(canvas, fixed, int(colour), cv2.LINE_AA, shift)
        cv2.fillPoly(ids, fixed, float(k), cv2.LINE_8, shift)
        pts = np.concatenate(polys)
        corners.append(pts)
        corner_ids.append(np.full(len(pts), k, np.float32))
    if not corners:
        return canvas, np.zeros((0, 2), np.float32)
    pts = np.concatenate(corners)
    pid = np.concatenate(corner_ids)
    # a corner survives if no later shape covers its 5x5 neighbourhood
    later = cv2.dilate(ids, np.ones((5, 5), np.uint8))
    ix = np.round(pts[:, 0]).astype(np.int64)
    iy = np.round(pts[:, 1]).astype(np.int64)
    ok = (ix >= 2) & (iy >= 2) & (ix < width - 2) & (iy < height - 2)
    ok[ok] = later[iy[ok], ix[ok]] <= pid[ok]
    return canvas, pts[ok].astype(np.float32)


# --------------------------------------------------------------------------- cube

_CUBE_FACES = np.array(  # corner indices of the 6 faces, counter-clockwise seen from outside
    [[0, 1, 2, 3], [5, 4, 7, 6], [4, 0, 3, 7], [1, 5, 6, 2], [4, 5, 1, 0], [3, 2, 6, 7]]
)
_CUBE_CORNERS = (
    np.array(
        [
            [-1, -1, -1],
            [1, -1, -1],
            [1, 1, -1],
            [-1, 1, -1],
            [-1, -1, 1],
            [1, -1, 1],
            [1, 1, 1],
            [-1, 1, 1],
        ],
        np.float64,
    )
    * 0.5
)


def _rot3(rng: np.random.Generator, max_deg: float, base: np.ndarray | None = None) -> np.ndarray:
    rvec = rng.uniform(-1, 1, 3) * np.deg2rad(max_deg)
    R, _ = cv2.Rodrigues(rvec)
    return R if base is None else R @ base


def project_cube(R: np.ndarray, t: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image corners (8, 2) of the unit cube at pose (R, t) and per-face front-facing flags."""
    cam = _CUBE_CORNERS @ R.T + t
    pix = cam @ K.T
    pix = pix[:, :2] / pix[:, 2:]
    front = np.zeros(6, bool)
    for f, idx in enumerate(_CUBE_FACES):
        centre = cam[idx].mean(0)
        outward = centre - t
        front[f] = float(np.dot(outward, centre)) < -1e-9
    return pix, front


def _face_homography(tex_size: int, quad: np.ndarray) -> np.ndarray:
    s = tex_size - 1.0
    src = np.array([[0, 0], [s, 0], [s, s], [0, s]], np.float32)
    return cv2.getPerspectiveTransform(src, quad.astype(np.float32)).astype(np.float64)


def render_cube(
    image: np.ndarray,
    labels: np.ndarray,
    textures: list[np.ndarray],
    corners: np.ndarray,
    front: np.ndarray,
) -> list[np.ndarray]:
    """Paint the front faces onto ``image`` and ``labels`` (in place); returns the texture ->
    image homography of every face (front-facing or not)."""
    h, w = image.shape
    homs = []
    for f in range(6):
        Ht = _face_homography(textures[f].shape[0], corners[_CUBE_FACES[f]])
        homs.append(Ht)
        if not front[f]:
            continue
        warped = cv2.warpPerspective(textures[f], Ht, (w, h), flags=cv2.INTER_LINEAR)
        ones = np.full(textures[f].shape, 255, np.uint8)
        cover = cv2.warpPerspective(ones, Ht, (w, h), flags=cv2.INTER_LINEAR) >= 128
        image[cover] = warped[cover]
        labels[cover] = f
    return homs


def _label_boundary_distance(labels: np.ndarray) -> np.ndarray:
    edge = np.zeros(labels.shape, bool)
    edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edge[1:, :] |= labels[1:, :] != labels[:-1, :]
    return cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 3)


# --------------------------------------------------------------------------- pair


def primitives_pair(
    rng: np.random.Generator,
    width: int,
    height: int,
    cfg: PrimitivesConfig | None = None,
    *,
    margin: float = 4.0,
) -> PairImages:
    """One synthetic pair (images, labeler, primitive corners as preferred queries)."""
    cfg = cfg if cfg is not None else PrimitivesConfig()
    j = cfg.shift_jitter

    # background: a canvas larger than the view, seen through H_bg in image 2
    bg_shift = cfg.background_shift * rng.uniform(1 - j, 1 + j)
    pad = int(np.ceil(bg_shift + 0.1 * max(width, height) + 8))
    size_lo = 0.04 * min(width, height) + 4
    canvas, bg_corners = draw_primitives(
        rng,
        height + 2 * pad,
        width + 2 * pad,
        int(rng.integers(*cfg.num_shapes)),
        (size_lo, 3 * size_lo),
    )
    level = get_level(cfg.background_level)
    s = cfg.background_homography_scale
    small = type(level)(
        "background",
        rotation_deg=level.rotation_deg * s,
        scale=(level.scale[0] ** s, level.scale[1] ** s),
        perspective=level.perspective * s,
        translation=0.0,
        aspect=level.aspect * s,
    )
    direction = rng.uniform(0, 2 * np.pi)
    H_bg = sample_homography(rng, small, width, height)
    H_bg[:2, :] += np.outer(bg_shift * np.array([np.cos(direction), np.sin(direction)]), H_bg[2])
    H_bg /= H_bg[2, 2]
    to_canvas = np.array([[1, 0, pad], [0, 1, pad], [0, 0, 1]], np.float64)
    image1 = canvas[pad : pad + height, pad : pad + width].copy()
    image2 = cv2.warpPerspective(
        canvas,
        to_canvas @ np.linalg.inv(H_bg),
        (width, height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REFLECT,
    )
    bg_corners = bg_corners - pad

    # cube: pinhole camera, edge 1, about cube_size of the image across
    f = float(max(width, height))
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    edge_px = rng.uniform(*cfg.cube_size) * min(width, height)
    depth = f / edge_px
    centre_px = np.array([width / 2, height / 2]) + rng.uniform(-0.1, 0.1, 2) * [width, height]
    t1 = np.r_[(centre_px - K[:2, 2]) * depth / f, depth]
    R1 = _rot3(rng, 50.0)
    cube_shift = cfg.cube_shift * rng.uniform(1 - j, 1 + j)
    cdir = rng.uniform(0, 2 * np.pi)
    t2 = (
        t1
        + np.r_[
            cube_shift * depth / f * np.array([np.cos(cdir), np.sin(cdir)]),
            rng.uniform(-0.05, 0.05) * depth,
        ]
    )
    R2 = _rot3(rng, 4.0, R1)
    corners1, front1 = project_cube(R1, t1, K)
    corners2, front2 = project_cube(R2, t2, K)
    tex = 128
    textures: list[np.ndarray] = []
    tex_corners: list[np.ndarray] = []
    for face in range(6):
        if front1[face] or front2[face]:
            t_img, t_pts = draw_primitives(rng, tex, tex, int(rng.integers(6, 12)), (10, 30))
            textures.append((t_img.astype(np.float32) * rng.uniform(0.55, 1.0)).astype(np.uint8))
            tex_corners.append(t_pts)
        else:
            textures.append(np.zeros((tex, tex), np.uint8))
            tex_corners.append(np.zeros((0, 2), np.float32))
    labels1 = np.full((height, width), BACKGROUND, np.int32)
    labels2 = np.full((height, width), BACKGROUND, np.int32)
    homs1 = render_cube(image1, labels1, textures, corners1, front1)
    homs2 = render_cube(image2, labels2, textures, corners2, front2)
    # layer homographies image 1 -> image 2: background, then faces 0..5
    layer_H = [H_bg] + [homs2[k] @ np.linalg.inv(homs1[k]) for k in range(6)]
    dist1 = _label_boundary_distance(labels1)
    dist2 = _label_boundary_distance(labels2)

    def pixel(points: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        ix = np.clip(np.round(points[:, 0]).astype(np.int64), 0, shape[1] - 1)
        iy = np.clip(np.round(points[:, 1]).astype(np.int64), 0, shape[0] - 1)
        return iy, ix

    def layer(points1: np.ndarray) -> np.ndarray:
        """Layer of each image-1 point: -1 background, 0..5 cube face."""
        return labels1[pixel(points1, labels1.shape)]

    def label(points1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lay = layer(points1)
        points2 = np.zeros_like(points1, dtype=np.float32)
        in_front = np.zeros(len(points1), bool)
        for k in np.unique(lay):
            sel = lay == k
            points2[sel], in_front[sel] = apply_homography(layer_H[k + 1], points1[sel])
        inside, ambiguous = border_labels(points2, in_front, width, height, margin)
        ambiguous |= dist1[pixel(points1, labels1.shape)] < margin + 1.0
        where2 = pixel(points2, labels2.shape)
        visible = inside & (labels2[where2] == lay)
        ambiguous |= inside & (dist2[where2] < margin + 1.0)
        return points2, visible, ambiguous

    preferred = [bg_corners[layer(bg_corners) == BACKGROUND]] if len(bg_corners) else []
    for k in np.flatnonzero(front1):
        if len(tex_corners[k]):
            on_face, _ = apply_homography(homs1[k], tex_corners[k])
            inside = (
                (on_face[:, 0] >= 0)
                & (on_face[:, 1] >= 0)
                & (on_face[:, 0] <= width - 1)
                & (on_face[:, 1] <= height - 1)
            )
            on_face = on_face[inside]
            preferred.append(on_face[layer(on_face) == k])
    pref = np.concatenate(preferred).astype(np.float32) if preferred else None
    return PairImages(image1, image2, label, H=None, preferred=pref, layer=layer)


class PrimitivesMaker:
    """Makes primitives samples for :class:`tracker.data.dataset.PairDataset`."""

    def __init__(self, config: PairConfig) -> None:
        self.config = config
        noise = max(config.jitter.noise_std, config.primitives.noise_std)
        self.jitter = replace(config.jitter, noise_std=noise)

    def __call__(
        self, rng: np.random.Generator, key: int = 0, attempt: int = 0
    ) -> NumpySample | None:
        cfg = self.config
        pair = primitives_pair(rng, cfg.width, cfg.height, cfg.primitives, margin=cfg.margin)
        pair.image1 = apply_photometric(pair.image1, rng, self.jitter)
        pair.image2 = apply_photometric(pair.image2, rng, self.jitter)
        return finish_sample(rng, pair, cfg)
