"""Z-buffered rasterisation of textured quads (the renderer's inner loop).

A quad is ``X(s, t) = P0 + s U + t V`` for ``s, t in [0, 1]``; texture pixel
centres sit at ``(s W - 0.5, t H - 0.5)``. For a camera ``(K, R, t)`` the 3x3
matrix ``M = K [U_c V_c P0_c]`` maps ``(s, t, 1)`` to ``z (u, v, 1)``, so its inverse
maps a pixel to ``(s, t, 1) / z``: the third component is the inverse depth, an
affine function of ``(u, v)``, and the inside test ``0 <= s, t <= 1`` needs no
division. Each visible quad is warped with ``cv2.warpPerspective`` into its
clipped bounding box only, and merged into the image where its inverse depth
beats the z-buffer (per pixel, not painter's order).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["NEAR", "PlaneSet", "RenderBuffers", "raycast", "render_planes"]

NEAR = 0.05  # metres; surfaces closer than this are not drawn
_EPS = 1e-5  # quads are grown by this fraction so shared edges leave no gaps


@dataclass
class PlaneSet:
    """Quads in world coordinates and their textures (mip pyramids, BGR uint8)."""

    origin: np.ndarray  # (P, 3)
    u_axis: np.ndarray  # (P, 3)  texture x direction, full width
    v_axis: np.ndarray  # (P, 3)  texture y direction, full height
    textures: list[list[np.ndarray]]  # per quad: mip levels
    kind: list[str] = field(default_factory=list)  # "wall", "floor", "ceiling", "box"

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, np.float64).reshape(-1, 3)
        self.u_axis = np.asarray(self.u_axis, np.float64).reshape(-1, 3)
        self.v_axis = np.asarray(self.v_axis, np.float64).reshape(-1, 3)
        # visible side: (U right, V down) as seen by the viewer => viewer on the V x U side
        n = np.cross(self.v_axis, self.u_axis)
        self.normal = n / np.linalg.norm(n, axis=1, keepdims=True)
        widths = np.array([t[0].shape[1] for t in self.textures], np.float64)
        self.texels_per_metre = widths / np.linalg.norm(self.u_axis, axis=1)

    def __len__(self) -> int:
        return len(self.origin)

    def corners(self) -> np.ndarray:
        """(P, 4, 3) corners in order P0, P0+U, P0+U+V, P0+V."""
        o, u, v = self.origin, self.u_axis, self.v_axis
        return np.stack([o, o + u, o + u + v, o + v], axis=1)


@dataclass
class RenderBuffers:
    image: np.ndarray  # (H, W, 3) uint8 BGR
    inv_depth: np.ndarray  # (H, W) float32, 0 where nothing was drawn
    plane_id: np.ndarray  # (H, W) int16, -1 where nothing was drawn

    @property
    def depth(self) -> np.ndarray:
        """(H, W) float32 z-depth in metres, inf where nothing was drawn."""
        with np.errstate(divide="ignore"):
            return np.where(self.inv_depth > 0, 1.0 / self.inv_depth, np.inf).astype(np.float32)


def _camera_matrices(
    planes: PlaneSet, K: np.ndarray, world_T_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Front-facing mask (P,) and inverse maps Minv (P, 3, 3): pixel -> (s, t, 1) / z."""
    R = world_T_cam[:3, :3]
    C = world_T_cam[:3, 3]
    dist = np.einsum("pi,pi->p", C[None] - planes.origin, planes.normal)
    front = dist > 1e-6
    Rcw = R.T
    o_c = (planes.origin - C) @ Rcw.T
    u_c = planes.u_axis @ Rcw.T
    v_c = planes.v_axis @ Rcw.T
    M = K[None] @ np.stack([u_c, v_c, o_c], axis=2)  # (P, 3, 3) columns U, V, P0
    Minv = np.zeros_like(M)
    Minv[front] = np.linalg.inv(M[front])
    return front, Minv


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (n, 3) to z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            f = (near - a[2]) / (b[2] - a[2])
            out.append(a + f * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _row_spans(Q: np.ndarray, rows: int, inv_near: float) -> tuple[np.ndarray, np.ndarray]:
    """Per bbox row, the x interval [xl, xr] where the quad's inside test holds.

    With ``q = Q (x, y, 1)``: ``-eps q2 <= q0 <= (1 + eps) q2``, the same for q1, and
    ``q2 < 1 / near``; each is linear in x for a fixed row. (``q2 > 0`` follows from
    the z-test against a buffer initialised to 0.) Empty rows get xl > xr.
    """
    y = np.arange(rows, dtype=np.float64)
    A = Q[:, 0]
    B = Q[:, 1][:, None] * y + Q[:, 2][:, None]  # (3, rows)
    e = _EPS
    alpha = np.array(
        [A[0] + e * A[2], (1 + e) * A[2] - A[0], A[1] + e * A[2], (1 + e) * A[2] - A[1], -A[2]]
    )
    beta = np.stack(
        [
            B[0] + e * B[2],
            (1 + e) * B[2] - B[0],
            B[1] + e * B[2],
            (1 + e) * B[2] - B[1],
            inv_near - B[2],
        ]
    )  # (5, rows); need a x + b >= 0
    xl = np.full(rows, -np.inf)
    xr = np.full(rows, np.inf)
    for a, b in zip(alpha, beta, strict=True):
        if a > 0:
            xl = np.maximum(xl, -b / a)
        elif a < 0:
            xr = np.minimum(xr, -b / a)
        else:
            xr = np.where(b < 0, -np.inf, xr)
    return np.ceil(xl), np.floor(xr)


def render_planes(
    planes: PlaneSet,
    K: np.ndarray,
    world_T_cam: np.ndarray,
    width: int,
    height: int,
    near: float = NEAR,
    draw_image: bool = True,
) -> RenderBuffers:
    """Render the quads seen from ``world_T_cam`` (4x4, camera x right y down z forward).

    ``draw_image=False`` fills only the depth and quad-index buffers (no texture warps).
    """
    image = np.zeros((height, width, 3), np.uint8)
    zbuf = np.zeros((height, width), np.float32)
    pid = np.full((height, width), -1, np.int16)
    front, Minv = _camera_matrices(planes, K, world_T_cam)
    R, C = world_T_cam[:3, :3], world_T_cam[:3, 3]
    corners_c = (planes.corners() - C) @ R  # (P, 4, 3): R^T (X - C)
    fx, fy = K[0, 0], K[1, 1]
    inv_near = 1.0 / near
    for i in np.flatnonzero(front):
        poly = corners_c[i]
        z = poly[:, 2]
        if z.max() < near:
            continue
        if z.min() < near:
            poly = _clip_near(poly, near)
            if len(poly) < 3:
                continue
        pix = poly @ K.T
        uv = pix[:, :2] / pix[:, 2:3]
        x0 = max(int(np.floor(uv[:, 0].min())) - 1, 0)
        y0 = max(int(np.floor(uv[:, 1].min())) - 1, 0)
        x1 = min(int(np.ceil(uv[:, 0].max())) + 2, width)
        y1 = min(int(np.ceil(uv[:, 1].max())) + 2, height)
        if x1 <= x0 or y1 <= y0:
            continue
        Q = Minv[i] @ np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])  # bbox px -> (s,t,1)/z
        xl, xr = _row_spans(Q, y1 - y0, inv_near)
        xl, xr = np.maximum(xl, 0.0), np.minimum(xr, float(x1 - x0 - 1))
        rows = np.flatnonzero(xl <= xr)
        if len(rows) == 0:
            continue
        # tighten the box to the rows / columns the quad really covers
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        c0 = max(int(np.ceil(xl[r0:r1].min())), 0)
        c1 = min(int(np.floor(xr[r0:r1].max())) + 1, x1 - x0)
        if c1 <= c0:
            continue
        bx0, by0, bw, bh = x0 + c0, y0 + r0, c1 - c0, r1 - r0
        Q = Q @ np.array([[1.0, 0, c0], [0, 1.0, r0], [0, 0, 1.0]])
        xl, xr = xl[r0:r1] - c0, xr[r0:r1] - c0
        zv = zbuf[by0 : by0 + bh, bx0 : bx0 + bw]
        xs = np.arange(bw, dtype=np.float32)
        ys = np.arange(bh, dtype=np.float32)
        q2 = (
            np.float32(Q[2, 0]) * xs[None, :]
            + (np.float32(Q[2, 1]) * ys + np.float32(Q[2, 2]))[:, None]
        )
        mask = q2 > zv
        mask &= xs[None, :] >= xl.astype(np.float32)[:, None]
        mask &= xs[None, :] <= xr.astype(np.float32)[:, None]
        np.copyto(zv, q2, where=mask)
        np.copyto(pid[by0 : by0 + bh, bx0 : bx0 + bw], np.int16(i), where=mask)
        if not draw_image:
            continue
        # mip level from the least minified vertex
        texels_per_px = planes.texels_per_metre[i] * poly[:, 2].min() / min(fx, fy)
        pyr = planes.textures[i]
        level = int(np.clip(np.floor(np.log2(max(texels_per_px, 1e-9)) + 0.3), 0, len(pyr) - 1))
        tex = pyr[level]
        th, tw = tex.shape[:2]
        A = np.array([[tw, 0, -0.5], [0, th, -0.5], [0, 0, 1.0]])
        warped = cv2.warpPerspective(
            tex,
            A @ Q,
            (bw, bh),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        np.copyto(image[by0 : by0 + bh, bx0 : bx0 + bw], warped, where=mask[:, :, None])
    return RenderBuffers(image, zbuf, pid)


def raycast(
    planes: PlaneSet,
    K: np.ndarray,
    world_T_cam: np.ndarray,
    pixels: np.ndarray,
    near: float = NEAR,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact z-depth (N,) and quad index (N,) of the nearest surface through each pixel.

    Depth is inf and index -1 where no quad is hit (or the hit is nearer than ``near``).
    """
    pts = np.asarray(pixels, np.float64).reshape(-1, 2)
    front, Minv = _camera_matrices(planes, K, world_T_cam)
    idx = np.flatnonzero(front)
    h = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)  # (N, 3)
    q = np.einsum("pij,nj->pni", Minv[idx], h)  # (P', N, 3)
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    ok = (q2 > 0) & (q2 < 1.0 / near)
    ok &= (q0 >= -_EPS * q2) & (q0 <= (1 + _EPS) * q2)
    ok &= (q1 >= -_EPS * q2) & (q1 <= (1 + _EPS) * q2)
    inv = np.where(ok, q2, 0.0)
    if len(idx) == 0:
        return np.full(len(pts), np.inf), np.full(len(pts), -1, np.int64)
    best = np.argmax(inv, axis=0)
    best_inv = inv[best, np.arange(len(pts))]
    with np.errstate(divide="ignore"):
        depth = np.where(best_inv > 0, 1.0 / best_inv, np.inf)
    plane = np.where(best_inv > 0, idx[best], -1)
    return depth, plane
