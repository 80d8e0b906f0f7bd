"""`render_pair`: two views of a random textured room, in memory, with exact geometry.

For tracker training ("rendered" pairs): real parallax, real occlusions by the
boxes, exact ground-truth correspondences and visibility via ``pair.tracks``.
Scenes are cached per worker (``pairs_per_scene`` consecutive seeds share one
scene), so a pair costs two renders.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from synthetic.config import PROFILES
from synthetic.errors import SyntheticConfigError
from synthetic.photometric import apply_photometric
from synthetic.scene import SyntheticScene
from synthetic.textures import TextureSource
from synthetic.trajectory_profiles import CameraPath

__all__ = ["PAIR_PROFILES", "RenderedPair", "render_pair"]

# profile -> sampling weight for training pairs
PAIR_PROFILES = {"handheld": 0.3, "fast": 0.2, "forward": 0.2, "occlusion": 0.2, "rotation": 0.1}


@dataclass
class RenderedPair:
    """Two rendered views. Images are grey uint8 (H, W) unless ``color=True`` (BGR)."""

    image1: np.ndarray
    image2: np.ndarray
    depth1: np.ndarray  # float32 (H, W) z-depth, metres
    depth2: np.ndarray
    pose1: np.ndarray  # (4, 4) world_T_camera
    pose2: np.ndarray
    K: np.ndarray  # (3, 3)
    scene: SyntheticScene

    def tracks(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact positions (N, 2) float32 in image 2 of ``points`` of image 1 and
        visibility (N,) bool (False = occluded or outside image 2)."""
        return self.scene.gt_tracks(points, self.pose1, self.pose2)


@lru_cache(maxsize=2)
def _scene(
    seed: int,
    width: int,
    height: int,
    textures: tuple[str, ...] | None,
    num_boxes: int,
    texel: float,
) -> SyntheticScene:
    return SyntheticScene.build(seed, width, height, None, textures, num_boxes, texel)


def render_pair(
    seed: int,
    width: int = 320,
    height: int = 256,
    textures: TextureSource | None = None,
    profile: str | None = None,
    max_gap: int = 8,
    motion_scale: tuple[float, float] = (0.5, 2.0),
    noise_sigma: float = 1.0,
    exposure_jitter: float = 0.15,
    color: bool = False,
    pairs_per_scene: int = 32,
    num_boxes: int = 5,
    texel_size: float = 0.005,
    antialias: int = 1,
) -> RenderedPair:
    """Render a random pair for ``seed`` (deterministic).

    The pair is two frames ``1..max_gap`` apart (at 30 Hz) on a random profile's
    path (``profile=None``: drawn from ``PAIR_PROFILES``), with speed and rotation
    rate scaled by a factor in ``motion_scale``; ``textures``: a photo folder or a list
    of folders (None = procedural); image 2's exposure differs by
    ``exp(U(-j, j))``. Scene ``seed // pairs_per_scene`` is built once and cached.
    """
    rng = np.random.default_rng([int(seed), 51])
    if profile is None:
        names = list(PAIR_PROFILES)
        w = np.array([PAIR_PROFILES[n] for n in names])
        profile = names[int(rng.choice(len(names), p=w / w.sum()))]
    elif profile not in PROFILES:
        raise SyntheticConfigError(f"unknown profile {profile!r}; use one of {sorted(PROFILES)}")
    if max_gap < 1:
        raise SyntheticConfigError(f"max_gap must be >= 1 frame, got {max_gap}")
    if textures is None:
        tex = None
    elif isinstance(textures, (str, Path)):
        tex = (str(textures),)
    else:
        tex = tuple(str(t) for t in textures)
    scene_seed = int(seed) // max(1, pairs_per_scene)
    scene = _scene(scene_seed, int(width), int(height), tex, num_boxes, float(texel_size))
    speed, rate, _, _ = PROFILES[profile]
    scale = rng.uniform(*motion_scale)
    path = CameraPath(profile, int(rng.integers(1 << 31)), speed * scale, rate * scale, 40.0)
    t1 = rng.uniform(0, 30.0)
    gap = int(rng.integers(1, max_gap + 1))
    pose1, pose2 = path.poses(np.array([t1, t1 + gap / 30.0]))
    b1, b2 = scene.render_buffers(pose1, antialias), scene.render_buffers(pose2, antialias)
    g2 = float(np.exp(rng.uniform(-exposure_jitter, exposure_jitter)))
    im1 = apply_photometric(b1.image, 1.0, noise_sigma, rng)
    im2 = apply_photometric(b2.image, g2, noise_sigma, rng)
    if not color:
        im1 = cv2.cvtColor(im1, cv2.COLOR_BGR2GRAY)
        im2 = cv2.cvtColor(im2, cv2.COLOR_BGR2GRAY)
    return RenderedPair(im1, im2, b1.depth, b2.depth, pose1, pose2, scene.K.copy(), scene)
