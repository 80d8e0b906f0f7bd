"""Pairs from the textured-room renderer (``synthetic.render_pair``).

Two views, 1 to ``PairConfig.max_gap`` frames apart, of a random room of textured planes
and boxes along a camera path: real parallax and true depth occlusions. Positions and
visibility come from the renderer's exact ``pair.tracks``; points near a depth
discontinuity (in either view) or the image border are left out as ambiguous. Room
textures: photos of all the split's folders (two scenes in three) or procedural ones;
procedural only when no photo data is found and no ``data_root`` was given.
``pairs_per_scene`` neighbouring samples share one room.
"""

from __future__ import annotations

import hashlib

import cv2
import numpy as np

from tracker.data.config import PairConfig
from tracker.data.dataset import NumpySample
from tracker.data.homography import PairImages, apply_photometric, border_labels
from tracker.data.photos import SPLITS, DataError, resolve_data_root
from tracker.data.sample import finish_sample

PAIRS_PER_SCENE = 32


def depth_edge_distance(depth: np.ndarray, rel_jump: float = 0.03) -> np.ndarray:
    """float32 (H, W): distance in px to the nearest depth discontinuity (relative jump)."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 1e6).astype(np.float32)
    edge = np.zeros(d.shape, bool)
    jump_x = np.abs(d[:, 1:] - d[:, :-1]) > rel_jump * np.minimum(d[:, 1:], d[:, :-1])
    jump_y = np.abs(d[1:, :] - d[:-1, :]) > rel_jump * np.minimum(d[1:, :], d[:-1, :])
    edge[:, 1:] |= jump_x
    edge[:, :-1] |= jump_x
    edge[1:, :] |= jump_y
    edge[:-1, :] |= jump_y
    return cv2.distanceTransform((~edge).astype(np.uint8), cv2.DIST_L2, 3)


class RenderedMaker:
    """Makes rendered samples for :class:`tracker.data.dataset.PairDataset`."""

    def __init__(self, config: PairConfig, split: str, seed: int = 0) -> None:
        try:
            from synthetic import render_pair
        except ImportError as exc:  # pragma: no cover - the renderer ships with the package
            raise DataError(
                f'make_pair_dataset("rendered", ...) needs the synthetic package ({exc}); '
                "install the vo-front package or use kind 'homography' / 'primitives'."
            ) from exc
        self._render = render_pair
        self.config = config
        self.folders: list[str] = []
        try:
            root = resolve_data_root(config.data_root)
            self.folders = [str(root / "photos" / name) for name in SPLITS[split]]
        except DataError:
            if config.data_root is not None:
                raise
        digest = hashlib.sha256(f"rendered/{split}/{seed}".encode()).digest()
        # a base far from those of the other splits and dataset seeds, on a scene boundary
        self.base = (int.from_bytes(digest[:5], "little") // PAIRS_PER_SCENE) * PAIRS_PER_SCENE

    def __call__(
        self, rng: np.random.Generator, key: int = 0, attempt: int = 0
    ) -> NumpySample | None:
        cfg = self.config
        render_seed = self.base + key + attempt * (1 << 45)
        scene_seed = render_seed // PAIRS_PER_SCENE
        textures = tuple(self.folders) if self.folders and scene_seed % 3 else None
        pair = self._render(
            render_seed,
            cfg.width,
            cfg.height,
            textures=textures,
            max_gap=cfg.max_gap,
            pairs_per_scene=PAIRS_PER_SCENE,
        )
        w, h, margin = cfg.width, cfg.height, cfg.margin
        edges1 = depth_edge_distance(pair.depth1)
        edges2 = depth_edge_distance(pair.depth2)

        def at(dist: np.ndarray, points: np.ndarray) -> np.ndarray:
            ix = np.clip(np.round(points[:, 0]).astype(np.int64), 0, w - 1)
            iy = np.clip(np.round(points[:, 1]).astype(np.int64), 0, h - 1)
            return dist[iy, ix]

        def label(points1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            points2, visible = pair.tracks(points1)
            finite = np.isfinite(points2).all(axis=1)
            points2 = np.clip(np.nan_to_num(points2, nan=-1e4), -1e4, 1e4).astype(np.float32)
            _, ambiguous = border_labels(points2, finite, w, h, margin)
            ambiguous |= at(edges1, points1) < margin + 1.0
            ambiguous |= finite & (at(edges2, points2) < margin + 1.0)
            return points2, visible & finite, ambiguous

        image1 = apply_photometric(pair.image1, rng, cfg.jitter)
        image2 = apply_photometric(pair.image2, rng, cfg.jitter)
        return finish_sample(rng, PairImages(image1, image2, label), cfg)
