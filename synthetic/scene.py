"""`SyntheticScene`: a textured room with boxes, a pinhole camera, and exact geometry.

World frame: x right, y down (gravity +y), z forward; metres. The room spans
x, z in [-4, 4] and y in [-1.5, 1.5] (floor at y = +1.5, the camera's eye height
is y = 0). One box stands in the centre, ``num_boxes`` more (some of them thin
free-standing panels) stand along the walls. Cameras move in the corridor
between them (see ``trajectory_profiles``), never inside a box.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from geometry.camera import PinholeCamera
from synthetic.checks import as_points, as_pose
from synthetic.config import SyntheticConfig
from synthetic.errors import SyntheticConfigError
from synthetic.raster import NEAR, PlaneSet, RenderBuffers, raycast, render_planes
from synthetic.textures import (
    TextureSource,
    find_photos,
    mip_pyramid,
    photo_collage,
    procedural_texture,
)

__all__ = ["ROOM_HALF", "Box", "SyntheticScene", "make_camera"]

ROOM_HALF = (4.0, 1.5, 4.0)  # half extents x, y, z
_PANEL = 2.7  # approximate panel size of walls, floor and ceiling (one texture each)
_MAX_TEX = 1024
_LIGHT = np.array([0.5, -0.8, 0.35]) / np.linalg.norm([0.5, -0.8, 0.35])
_DOWN = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Box:
    """An upright box standing on the floor: centre (x, z), half sizes, height, yaw."""

    x: float
    z: float
    half_x: float
    half_z: float
    height: float
    yaw: float

    def footprint(self) -> np.ndarray:
        """(4, 2) corner (x, z) coordinates."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [self.half_x, self.half_z]
        rot = np.array([[c, s], [-s, c]])  # x' = c x + s z, z' = -s x + c z (yaw about +y)
        return local @ rot.T + [self.x, self.z]


def make_camera(width: int, height: int, focal: float | None = None) -> PinholeCamera:
    """Pinhole camera, principal point at the image centre, f = 525 * width / 640 by default."""
    f = 525.0 * width / 640.0 if focal is None else float(focal)
    return PinholeCamera(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def _quad(center, normal, right, width, height):
    """(P0, U, V) of a quad seen from the side ``normal`` points to, ``right`` to the right."""
    n = np.asarray(normal, float)
    r = np.asarray(right, float)
    v = np.cross(-n, r)  # down as seen by the viewer (camera y = z x x)
    u_ax, v_ax = r * width, v * height
    return np.asarray(center, float) - u_ax / 2 - v_ax / 2, u_ax, v_ax


def _panels(p0, u, v, nu, nv):
    for j in range(nv):
        for i in range(nu):
            yield p0 + u * (i / nu) + v * (j / nv), u / nu, v / nv


def _room_quads():
    X, Y, Z = ROOM_HALF
    quads = []  # (P0, U, V, kind)
    walls = [  # centre, inward normal, width
        ((0, 0, Z), (0, 0, -1), 2 * X),
        ((0, 0, -Z), (0, 0, 1), 2 * X),
        ((X, 0, 0), (-1, 0, 0), 2 * Z),
        ((-X, 0, 0), (1, 0, 0), 2 * Z),
    ]
    for c, n, w in walls:
        r = np.cross(_DOWN, -np.asarray(n, float))
        p0, u, v = _quad(c, n, r, w, 2 * Y)
        nu = max(1, round(w / _PANEL))
        quads += [(*q, "wall") for q in _panels(p0, u, v, nu, 1)]
    for y, n, kind in ((Y, (0, -1, 0), "floor"), (-Y, (0, 1, 0), "ceiling")):
        p0, u, v = _quad((0, y, 0), n, (1, 0, 0), 2 * X, 2 * Z)
        nu, nv = max(1, round(2 * X / _PANEL)), max(1, round(2 * Z / _PANEL))
        quads += [(*q, kind) for q in _panels(p0, u, v, nu, nv)]
    return quads


def _box_quads(b: Box):
    c, s = np.cos(b.yaw), np.sin(b.yaw)
    ax = np.array([c, 0, -s])  # box local x in world
    az = np.array([s, 0, c])  # box local z in world
    floor = ROOM_HALF[1]
    mid = np.array([b.x, floor - b.height / 2, b.z])
    quads = []
    for axis, half, other in ((ax, b.half_x, b.half_z), (az, b.half_z, b.half_x)):
        for sign in (1, -1):
            n = sign * axis
            r = np.cross(_DOWN, -n)
            quads.append((*_quad(mid + n * half, n, r, 2 * other, b.height), "box"))
    top = mid - _DOWN * b.height / 2
    quads.append((*_quad(top, -_DOWN, ax, 2 * b.half_x, 2 * b.half_z), "box"))
    return quads


def _layout(rng: np.random.Generator, num_boxes: int) -> list[Box]:
    """Central box plus boxes/panels along the walls, clear of the camera corridor."""
    X = ROOM_HALF[0]
    boxes = [
        Box(0.0, 0.0, *rng.uniform(0.35, 0.5, 2), rng.uniform(1.2, 2.4), rng.uniform(0, np.pi / 2))
    ]
    sides = rng.permutation(np.tile(np.arange(4), 3))[:num_boxes]
    for side in sides:
        thin = rng.random() < 0.35
        hd = 0.03 if thin else rng.uniform(0.15, 0.4)  # half depth (towards the wall)
        hw = rng.uniform(0.4, 0.8) if thin else rng.uniform(0.2, 0.6)
        h = rng.uniform(1.4, 2.6) if thin else rng.uniform(0.5, 2.4)
        along = rng.uniform(-X + 1.0, X - 1.0)
        perp = rng.uniform(2.75 + hd, X - 0.05 - hd)
        yaw = rng.uniform(-0.25, 0.25)
        if side == 0:
            boxes.append(Box(along, perp, hw, hd, h, yaw))
        elif side == 1:
            boxes.append(Box(along, -perp, hw, hd, h, yaw))
        elif side == 2:
            boxes.append(Box(perp, along, hd, hw, h, yaw))
        else:
            boxes.append(Box(-perp, along, hd, hw, h, yaw))
    return boxes


def _photo_grid(width_m: float, height_m: float, photo_m: float = 1.4) -> tuple[int, int]:
    return max(1, int(np.ceil(width_m / photo_m))), max(1, int(np.ceil(height_m / photo_m)))


def _tex_size(metres: float, texel: float) -> int:
    return int(np.clip(round(metres / texel / 8) * 8, 16, _MAX_TEX))


class SyntheticScene:
    """The textured room: render a pose, ray-cast exact depth, project and track points."""

    def __init__(self, planes: PlaneSet, camera: PinholeCamera, boxes: list[Box]) -> None:
        self.planes = planes
        self.camera = camera
        self.boxes = boxes

    # --- construction -----------------------------------------------------------------
    @classmethod
    def build(
        cls,
        seed: int = 0,
        width: int = 640,
        height: int = 480,
        focal: float | None = None,
        textures: TextureSource | None = None,
        num_boxes: int = 5,
        texel_size: float = 0.005,
    ) -> SyntheticScene:
        """Random layout and textures for ``seed``: procedural, or photos when ``textures``
        is a folder (or a list of folders)."""
        SyntheticConfig(
            seed=seed,
            width=width,
            height=height,
            focal=focal,
            textures=textures,
            num_boxes=num_boxes,
            texel_size=texel_size,
        ).validate()
        rng = np.random.default_rng([int(seed), 11])
        tex_rng = np.random.default_rng([int(seed), 12])
        boxes = _layout(rng, num_boxes)
        quads = _room_quads()
        for b in boxes:
            quads += _box_quads(b)
        photos = find_photos(textures) if textures is not None else None
        if photos is not None:  # a photo covers at most ~1.4 m: big quads get a grid of photos
            grids = [_photo_grid(np.linalg.norm(q[1]), np.linalg.norm(q[2])) for q in quads]
            need = sum(nx * ny for nx, ny in grids)
            choice = iter(tex_rng.choice(len(photos), need, replace=len(photos) < need))
        texs = []
        for k, (_, u, v, _kind) in enumerate(quads):
            tw = _tex_size(np.linalg.norm(u), texel_size)
            th = _tex_size(np.linalg.norm(v), texel_size)
            if photos is not None:
                nx, ny = grids[k]
                paths = [photos[int(next(choice))] for _ in range(nx * ny)]
                tex = photo_collage(paths, tex_rng, tw, th, nx, ny)
            else:
                tex = procedural_texture(tex_rng, tw, th)
            n = np.cross(v, u)
            n /= np.linalg.norm(n)  # half-Lambert shading: faces of a box differ in brightness
            shade = 0.45 + 0.55 * (0.5 + 0.5 * float(n @ _LIGHT)) + tex_rng.uniform(-0.05, 0.05)
            tex = np.clip(tex.astype(np.float32) * shade, 0, 255).astype(np.uint8)
            texs.append(mip_pyramid(tex))
        planes = PlaneSet(
            origin=np.array([q[0] for q in quads]),
            u_axis=np.array([q[1] for q in quads]),
            v_axis=np.array([q[2] for q in quads]),
            textures=texs,
            kind=[q[3] for q in quads],
        )
        return cls(planes, make_camera(width, height, focal), boxes)

    @classmethod
    def from_config(cls, config: SyntheticConfig) -> SyntheticScene:
        c = config.validate()
        return cls.build(c.seed, c.width, c.height, c.focal, c.textures, c.num_boxes, c.texel_size)

    # --- camera -----------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.camera.width, self.camera.height

    # --- rendering --------------------------------------------------------------------
    def render_buffers(self, pose: np.ndarray, antialias: int = 1) -> RenderBuffers:
        """Image, inverse depth and quad-index buffers for ``pose`` (world_T_camera).

        ``antialias=s > 1`` renders the image at s times the size and box-filters it
        down (anti-aliased edges, about s^2 times the cost); depth and quad index
        stay exact at the pixel centres.
        """
        T = _pose(pose)
        w, h = self.size
        if antialias == 1:
            return render_planes(self.planes, self.K, T, w, h)
        if not (isinstance(antialias, int) and 1 <= antialias <= 4):
            raise SyntheticConfigError(f"antialias must be 1..4 (supersampling), got {antialias!r}")
        s = antialias
        Ks = self.K.copy()
        Ks[:2, :2] *= s
        Ks[:2, 2] = (Ks[:2, 2] + 0.5) * s - 0.5  # pixel centres of the big image
        big = render_planes(self.planes, Ks, T, w * s, h * s).image
        exact = render_planes(self.planes, self.K, T, w, h, draw_image=False)
        exact.image = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
        return exact

    def render(self, pose: np.ndarray, antialias: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(image BGR uint8 (H, W, 3), depth float32 (H, W) z in metres) for ``pose``."""
        buf = self.render_buffers(pose, antialias)
        return buf.image, buf.depth

    def depth_at(self, pose: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """Exact z-depth (N,) of the visible surface at sub-pixel ``pixels`` (N, 2)."""
        return raycast(self.planes, self.K, _pose(pose), as_points(pixels, 2, "pixels"))[0]

    # --- geometry ---------------------------------------------------------------------
    def project(self, pose: np.ndarray, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixels (N, 2) and camera z (N,) (pixels NaN where z <= 0)."""
        T = _pose(pose)
        pw = as_points(points_world, 3, "points_world")
        pc = (pw - T[:3, 3]) @ T[:3, :3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc @ self.K.T)[:, :2] / z[:, None]
        uv[z <= 0] = np.nan
        return uv, z

    def backproject(self, pose: np.ndarray, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) with z-depths (N,) -> world points (N, 3)."""
        T = _pose(pose)
        uv = as_points(pixels, 2, "pixels")
        d = np.asarray(depth, np.float64).reshape(-1)
        if d.shape != (len(uv),):
            raise SyntheticConfigError(f"depth must have shape ({len(uv)},), got {d.shape}")
        rays = np.concatenate([uv, np.ones((len(uv), 1))], 1) @ np.linalg.inv(self.K).T
        return (rays * d[:, None]) @ T[:3, :3].T + T[:3, 3]

    def gt_tracks(
        self, points: np.ndarray, pose1: np.ndarray, pose2: np.ndarray, rel_tol: float = 1e-4
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact ground-truth tracks: positions (N, 2) float32 in view 2 and visibility (N,).

        A point is visible in view 2 when it projects inside the image (pixel centres
        span [-0.5, W - 0.5)), in front of the near plane, and the surface ray-cast
        through its projection is the point itself (depth within ``rel_tol``).
        """
        pts = as_points(points, 2, "points")
        d1 = self.depth_at(pose1, pts)
        ok1 = np.isfinite(d1)
        Xw = self.backproject(pose1, pts, np.where(ok1, d1, 1.0))
        uv2, z2 = self.project(pose2, Xw)
        w, h = self.size
        inside = ok1 & (z2 > NEAR) & np.all(np.isfinite(uv2), axis=1)
        inside &= (uv2[:, 0] >= -0.5) & (uv2[:, 0] < w - 0.5)
        inside &= (uv2[:, 1] >= -0.5) & (uv2[:, 1] < h - 0.5)
        visible = inside.copy()
        if inside.any():
            d2 = self.depth_at(pose2, uv2[inside])
            visible[inside] = np.abs(d2 - z2[inside]) <= rel_tol * z2[inside] + 1e-6
        return np.nan_to_num(uv2, nan=-1.0).astype(np.float32), visible


def _pose(pose: np.ndarray) -> np.ndarray:
    return as_pose(pose)
