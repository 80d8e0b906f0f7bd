"""Textures for the scene's planes: procedural (the default) or real photos from a folder.

Procedural textures are built to be tracked: multi-scale colour noise under many
random filled shapes, lines, checker patches and glyphs, so corners and edges
exist at every scale. Each texture is a BGR uint8 image plus a mip pyramid
(exact 2x area averaging, so texture coordinates stay consistent across levels).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from synthetic.errors import SyntheticFileError

__all__ = [
    "IMAGE_SUFFIXES",
    "TextureSource",
    "find_photos",
    "load_photo",
    "mip_pyramid",
    "photo_collage",
    "procedural_texture",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".webp")
_MIP_LEVELS = 4
_RADII = np.array([3, 6, 12, 24, 48])  # shape sizes in texels, small ones most common
_P_RADII = np.array([0.4, 0.3, 0.17, 0.09, 0.04])


def _colour(rng: np.random.Generator) -> tuple[int, int, int]:
    return tuple(int(v) for v in rng.integers(0, 256, size=3))  # type: ignore[return-value]


def _noise(rng: np.random.Generator, h: int, w: int, channels: int = 2) -> np.ndarray:
    """Multi-scale value noise in [0, 1], float32 (h, w, channels)."""
    out = np.zeros((h, w, channels), np.float32)
    total = 0.0
    for octave, cell in enumerate((128, 64, 32, 16, 8, 4)):
        gh, gw = max(2, h // cell + 2), max(2, w // cell + 2)
        grid = rng.random((gh, gw, channels), dtype=np.float32)
        amp = 0.75**octave
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC).reshape(out.shape)
        total += amp
    out /= total
    lo, hi = out.min(), out.max()
    return (out - lo) / max(hi - lo, 1e-6)


def procedural_texture(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A rich, corner-rich BGR uint8 texture of the given size."""
    w, h = int(width), int(height)
    c0, c1, c2 = (np.array(_colour(rng), np.float32) for _ in range(3))
    n = _noise(rng, h, w)
    base = c0 + (c1 - c0) * n[:, :, :1] + (c2 - c0) * (0.6 * n[:, :, 1:] - 0.3)
    img = base.clip(0, 255).astype(np.uint8)
    area = w * h
    n_shapes = int(np.clip(area / 280, 40, 4000))
    # draw all random numbers at once (per-shape generator calls dominate otherwise)
    kinds = rng.integers(0, 6, n_shapes)
    radii = (rng.choice(_RADII, n_shapes, p=_P_RADII) * rng.uniform(0.6, 1.5, n_shapes)).astype(
        np.int64
    ) + 2
    centres = rng.integers(0, [w, h], (n_shapes, 2))
    cols = rng.integers(0, 256, (n_shapes, 3))
    offsets = rng.uniform(-1, 1, (n_shapes, 2))
    verts = rng.integers(3, 7, n_shapes)
    angles = rng.uniform(0, 2 * np.pi, (n_shapes, 6))
    spread = rng.uniform(0.4, 1.6, (n_shapes, 6))
    thick = rng.integers(1, 4, n_shapes)
    letters = rng.integers(65, 91, (n_shapes, 3))
    n_letters = rng.integers(1, 4, n_shapes)
    for k in range(n_shapes):
        kind, r = int(kinds[k]), int(radii[k])
        cx, cy = int(centres[k, 0]), int(centres[k, 1])
        col = tuple(int(c) for c in cols[k])
        if kind == 0:
            cv2.circle(img, (cx, cy), r, col, -1, cv2.LINE_AA)
        elif kind == 1:
            x2, y2 = cx + int(2 * r * offsets[k, 0]), cy + int(2 * r * offsets[k, 1])
            cv2.rectangle(img, (cx, cy), (x2, y2), col, -1)
        elif kind in (2, 3):
            m = int(verts[k])
            ang = np.sort(angles[k, :m])
            rad = r * spread[k, :m]
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
            cv2.fillPoly(img, [pts], col, cv2.LINE_AA)
        elif kind == 4:
            x2, y2 = cx + int(4 * r * offsets[k, 0]), cy + int(4 * r * offsets[k, 1])
            cv2.line(img, (cx, cy), (x2, y2), col, int(thick[k]), cv2.LINE_AA)
        else:
            text = "".join(chr(int(c)) for c in letters[k, : n_letters[k]])
            scale = float(np.clip(r / 20, 0.3, 1.5))
            font = cv2.FONT_HERSHEY_SIMPLEX
            cv2.putText(img, text, (cx, cy), font, scale, col, 1 if scale < 0.8 else 2, cv2.LINE_AA)
    # a few checkerboard patches
    for _ in range(int(np.clip(area / 30000, 2, 16))):
        sq = int(rng.integers(3, 12))
        nx, ny = int(rng.integers(2, 7)), int(rng.integers(2, 7))
        x0 = int(rng.integers(0, max(1, w - nx * sq)))
        y0 = int(rng.integers(0, max(1, h - ny * sq)))
        ca, cb = _colour(rng), _colour(rng)
        for j in range(ny):
            for i in range(nx):
                col = ca if (i + j) % 2 == 0 else cb
                p0 = (x0 + i * sq, y0 + j * sq)
                p1 = (x0 + (i + 1) * sq - 1, y0 + (j + 1) * sq - 1)
                cv2.rectangle(img, p0, p1, col, -1)
    return img


TextureSource = str | Path | Sequence[str | Path]


def find_photos(folders: TextureSource) -> list[Path]:
    """Sorted image files directly inside ``folders`` (one folder or several, in order);
    SyntheticFileError if a folder is missing or holds no images."""
    paths = [folders] if isinstance(folders, (str, Path)) else list(folders)
    if not paths:
        raise SyntheticFileError("textures: an empty list of folders; pass at least one folder")
    files: list[Path] = []
    for folder in paths:
        p = Path(folder)
        if not p.is_dir():
            raise SyntheticFileError(
                f"textures folder {str(p)!r} does not exist or is not a directory; pass a "
                "folder of photos (e.g. ../shared/data/photos/bsds_train) or omit it for "
                "procedural textures"
            )
        found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
        if not found:
            raise SyntheticFileError(
                f"textures folder {str(p)!r} holds no images ({', '.join(IMAGE_SUFFIXES)}); "
                "pass a folder of photos or omit it for procedural textures"
            )
        files += found
    return files


def load_photo(path: Path, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Read a photo, take a random crop of the target aspect, random flip, resize (BGR uint8)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SyntheticFileError(
            f"texture image {str(path)!r} cannot be read; remove or replace it"
        )
    ih, iw = img.shape[:2]
    aspect = width / height
    cw, ch = (iw, int(round(iw / aspect))) if iw / ih < aspect else (int(round(ih * aspect)), ih)
    cw, ch = max(1, min(cw, iw)), max(1, min(ch, ih))
    # crop a random 0.7-1.0 of the largest crop of that aspect
    f = rng.uniform(0.7, 1.0)
    cw2, ch2 = max(1, int(cw * f)), max(1, int(ch * f))
    x0 = int(rng.integers(0, iw - cw2 + 1))
    y0 = int(rng.integers(0, ih - ch2 + 1))
    crop = img[y0 : y0 + ch2, x0 : x0 + cw2]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    interp = cv2.INTER_AREA if cw2 > width else cv2.INTER_CUBIC
    return cv2.resize(np.ascontiguousarray(crop), (width, height), interpolation=interp)


def photo_collage(
    paths: list[Path], rng: np.random.Generator, width: int, height: int, nx: int, ny: int
) -> np.ndarray:
    """An (height, width) BGR texture tiled with nx x ny photos (random crops, see load_photo)."""
    out = np.empty((height, width, 3), np.uint8)
    xs = np.linspace(0, width, nx + 1).round().astype(int)
    ys = np.linspace(0, height, ny + 1).round().astype(int)
    k = 0
    for j in range(ny):
        for i in range(nx):
            w, h = xs[i + 1] - xs[i], ys[j + 1] - ys[j]
            out[ys[j] : ys[j + 1], xs[i] : xs[i + 1]] = load_photo(paths[k], rng, w, h)
            k += 1
    return out


def mip_pyramid(texture: np.ndarray, levels: int = _MIP_LEVELS) -> list[np.ndarray]:
    """Level 0 = texture; each next level halves both sides (texture sides must be
    divisible by 2**(levels-1) for exact alignment; smaller levels stop early)."""
    pyr = [texture]
    for _ in range(levels - 1):
        t = pyr[-1]
        h, w = t.shape[:2]
        if h % 2 or w % 2 or h < 8 or w < 8:
            break
        pyr.append(cv2.resize(t, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    return pyr
