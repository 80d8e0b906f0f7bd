"""Camera models: pinhole, pinhole + OpenCV radial-tangential, OpenCV fisheye (equidistant).

All methods are vectorised numpy over N points and return float64:

- ``project(points_cam (N, 3)) -> (N, 2)`` pixels, distortion applied. Points with
  z <= 0 (behind the camera) give NaN.
- ``unproject(pixels (N, 2)) -> (N, 3)`` rays with z = 1, distortion removed.
- ``undistort_points(pixels (N, 2)) -> (N, 2)`` normalised coordinates (x/z, y/z).
  Pixels whose distortion cannot be inverted (outside the model's valid,
  monotonic region, or no convergence) give NaN.

Undistortion is solved in numpy (Newton on the 2x2 radtan system, 1-D Newton on
theta for the fisheye); it does not use ``cv2.undistortPointsIter`` (gone in
OpenCV 5).
"""

from __future__ import annotations

import abc
import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "Camera",
    "EquidistantCamera",
    "PinholeCamera",
    "RadTanCamera",
    "camera_from_dict",
]

_MAX_ITERS = 30
_TOL = 1e-12  # convergence on the normalised-plane residual
_ACCEPT = 1e-8  # a result whose final residual is above this is NaN


def _points(a: np.ndarray, dim: int, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got {np.shape(a)}")
    return arr


def _first_fold(deriv, hi: float, n: int = 20001) -> float:
    """First x in (0, hi] where ``deriv(x)`` (1 at x = 0) reaches 0; inf if it stays > 0.

    Dense grid then bisection: robust where polynomial root finders are not
    (coefficients spanning many orders of magnitude).
    """
    x = np.linspace(0.0, hi, n)
    bad = np.flatnonzero(deriv(x) <= 0)
    if not bad.size:
        return math.inf
    lo, up = float(x[bad[0] - 1]), float(x[bad[0]])
    for _ in range(60):
        mid = 0.5 * (lo + up)
        lo, up = (mid, up) if deriv(np.array([mid]))[0] > 0 else (lo, mid)
    return lo


class Camera(abc.ABC):
    """Base camera: image size, intrinsics K (3x3) and a distortion vector."""

    model: str = ""

    def __init__(
        self,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        distortion: np.ndarray | list | tuple = (),
    ) -> None:
        for key, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"camera {key} must be a positive integer, got {v!r}")
        for key, v in (("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
                raise ValueError(f"camera {key} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ValueError(f"camera {key} must be finite, got {v!r}")
        if fx <= 0 or fy <= 0:
            raise ValueError(f"camera focal lengths must be positive, got fx={fx!r} fy={fy!r}")
        self.width = int(width)
        self.height = int(height)
        self.K = np.array(
            [[float(fx), 0.0, float(cx)], [0.0, float(fy), float(cy)], [0.0, 0.0, 1.0]]
        )
        self.distortion = self._check_distortion(distortion)

    # --- intrinsics -------------------------------------------------------------------
    @property
    def fx(self) -> float:
        """Focal length in x (px)."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length in y (px)."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x (px)."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y (px)."""
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    def _check_distortion(self, d: np.ndarray | list | tuple) -> np.ndarray:
        arr = np.asarray(d, dtype=np.float64).ravel()
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{type(self).__name__} distortion must be finite, got {list(arr)}")
        return arr

    # --- distortion on the normalised plane --------------------------------------------
    @abc.abstractmethod
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Undistorted normalised (N, 2) -> distorted normalised (N, 2)."""

    @abc.abstractmethod
    def undistort_normalized(self, xy_d: np.ndarray) -> np.ndarray:
        """Distorted normalised (N, 2) -> undistorted normalised (N, 2); NaN if no inverse."""

    @property
    def valid_radius(self) -> float:
        """Largest undistorted normalised radius sqrt(x^2 + y^2) where the radial
        distortion is still monotonic (invertible); ``inf`` when it never folds.

        ``project`` gives NaN beyond it: past the fold a point would land on the
        pixel of a different, nearer ray.
        """
        return math.inf

    # --- public API --------------------------------------------------------------------
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) -> pixels (N, 2); NaN where z <= 0 or beyond
        ``valid_radius``."""
        P = _points(points_cam, 3, "points_cam")
        z = P[:, 2]
        ok = z > 0
        xy = np.full((len(P), 2), np.nan)
        xy[ok] = P[ok, :2] / z[ok, None]
        with np.errstate(invalid="ignore"):
            far = np.hypot(xy[:, 0], xy[:, 1]) > self.valid_radius
        xy[far | ~np.all(np.isfinite(xy), axis=1)] = np.nan
        xy_d = self.distort(xy)
        return self._to_pixels(xy_d)

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> rays (N, 3) with z = 1 (distortion removed)."""
        xy = self.undistort_points(pixels)
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1)

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> undistorted normalised image coordinates (N, 2)."""
        px = _points(pixels, 2, "pixels")
        xy_d = np.stack([(px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy], axis=1)
        xy_d[~np.all(np.isfinite(xy_d), axis=1)] = np.nan
        return self.undistort_normalized(xy_d)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> pixels (N, 2) of the ideal pinhole camera with the same K."""
        return self._to_pixels(self.undistort_points(pixels))

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: pixel inside [margin - 0.5, size - 0.5 - margin) on both axes."""
        px = _points(pixels, 2, "pixels")
        lo = margin - 0.5
        with np.errstate(invalid="ignore"):
            return (
                (px[:, 0] >= lo)
                & (px[:, 1] >= lo)
                & (px[:, 0] < self.width - 0.5 - margin)
                & (px[:, 1] < self.height - 0.5 - margin)
            )

    def scaled(self, factor: float) -> Camera:
        """The camera for the image resized by ``factor`` (pixel centres kept consistent)."""
        if not factor > 0 or not math.isfinite(factor):
            raise ValueError(f"scale factor must be positive and finite, got {factor!r}")
        w = round(self.width * factor)
        h = round(self.height * factor)
        if w < 1 or h < 1:
            raise ValueError(f"scale factor {factor} makes an empty image from {self.size}")
        return type(self)(
            w,
            h,
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
            self.distortion.copy(),
        )

    def to_dict(self) -> dict[str, Any]:
        """The camera.yaml mapping (plain Python types)."""
        return {
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": [float(v) for v in self.distortion],
        }

    def _to_pixels(self, xy: np.ndarray) -> np.ndarray:
        return np.stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy], axis=1)

    def __eq__(self, other: object) -> bool:
        return (
            type(self) is type(other)
            and self.size == other.size  # type: ignore[attr-defined]
            and np.array_equal(self.K, other.K)  # type: ignore[attr-defined]
            and np.array_equal(self.distortion, other.distortion)  # type: ignore[attr-defined]
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        d = ", ".join(f"{v:.6g}" for v in self.distortion)
        return (
            f"{type(self).__name__}({self.width}x{self.height}, fx={self.fx:.6g}, "
            f"fy={self.fy:.6g}, cx={self.cx:.6g}, cy={self.cy:.6g}, distortion=[{d}])"
        )


class PinholeCamera(Camera):
    """Ideal pinhole camera, no distortion."""

    model = "pinhole"

    def _check_distortion(self, d: np.ndarray | list | tuple) -> np.ndarray:
        arr = super()._check_distortion(d)
        if arr.size and np.any(arr != 0):
            raise ValueError(
                f"PinholeCamera has no distortion, got {list(arr)}; use RadTanCamera for "
                "k1 k2 p1 p2 [k3] or EquidistantCamera for fisheye k1..k4"
            )
        return np.zeros(0)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        return np.array(xy, dtype=np.float64)

    def undistort_normalized(self, xy_d: np.ndarray) -> np.ndarray:
        return np.array(xy_d, dtype=np.float64)


class RadTanCamera(Camera):
    """Pinhole + OpenCV radial-tangential distortion ``[k1, k2, p1, p2, k3]``.

    Four coefficients are accepted (k3 = 0). ``distortion`` always holds five.
    """

    model = "pinhole"

    def _check_distortion(self, d: np.ndarray | list | tuple) -> np.ndarray:
        arr = super()._check_distortion(d)
        if arr.size == 4:
            arr = np.append(arr, 0.0)
        if arr.size != 5:
            raise ValueError(
                f"RadTanCamera distortion must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], "
                f"got {arr.size} values"
            )
        return arr

    @functools.cached_property
    def valid_radius(self) -> float:
        # d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)], u = r^2
        # (tangential terms are ignored for this limit: they are tiny in practice).
        k1, k2, _, _, k3 = self.distortion

        def deriv(r: np.ndarray) -> np.ndarray:
            u = r * r
            return 1.0 + u * (3.0 * k1 + u * (5.0 * k2 + u * 7.0 * k3))

        # Searched up to r = 20 (87 degrees off axis); a pinhole model means nothing beyond.
        return _first_fold(deriv, 20.0)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2, k3 = self.distortion
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def _jacobian(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        k1, k2, p1, p2, k3 = self.distortion
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        j00 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j10 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j11 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        return j00, j01, j10, j11

    def undistort_normalized(self, xy_d: np.ndarray) -> np.ndarray:
        xy_d = np.asarray(xy_d, dtype=np.float64)
        xy = xy_d.copy()
        finite = np.all(np.isfinite(xy_d), axis=1)
        active = finite.copy()
        for _ in range(_MAX_ITERS):
            if not np.any(active):
                break
            cur = xy[active]
            res = self.distort(cur) - xy_d[active]
            j00, j01, j10, j11 = self._jacobian(cur[:, 0], cur[:, 1])
            det = j00 * j11 - j01 * j10
            bad = np.abs(det) < 1e-12
            det = np.where(bad, 1.0, det)
            dx = (j11 * res[:, 0] - j01 * res[:, 1]) / det
            dy = (-j10 * res[:, 0] + j00 * res[:, 1]) / det
            step = np.stack([dx, dy], axis=1)
            # Damp huge steps so a far-out start cannot jump into another branch.
            norm = np.linalg.norm(step, axis=1, keepdims=True)
            lim = 0.5 * (1.0 + np.linalg.norm(cur, axis=1, keepdims=True))
            step = np.where(norm > lim, step * lim / np.maximum(norm, 1e-300), step)
            cur = cur - np.where(bad[:, None], 0.0, step)
            xy[active] = cur
            done = np.max(np.abs(res), axis=1) < _TOL
            idx = np.flatnonzero(active)
            active[idx[done | bad]] = False
        return self._validate(xy, xy_d, finite)

    def _validate(self, xy: np.ndarray, xy_d: np.ndarray, finite: np.ndarray) -> np.ndarray:
        out = np.full_like(xy_d, np.nan)
        if not np.any(finite):
            return out
        cand = xy[finite]
        with np.errstate(invalid="ignore", over="ignore"):
            res = np.max(np.abs(self.distort(cand) - xy_d[finite]), axis=1)
            j00, j01, j10, j11 = self._jacobian(cand[:, 0], cand[:, 1])
            # A valid inverse lies where the map is locally orientation-preserving.
            ok = (res < _ACCEPT) & (j00 * j11 - j01 * j10 > 0) & np.all(np.isfinite(cand), axis=1)
        out[np.flatnonzero(finite)[ok]] = cand[ok]
        return out


class EquidistantCamera(Camera):
    """OpenCV fisheye (Kannala-Brandt equidistant) model, distortion ``[k1, k2, k3, k4]``.

    theta = atan(r), theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),
    distorted = (theta_d / r) * (x, y), as ``cv2.fisheye.projectPoints`` (no skew).
    """

    model = "fisheye"

    def _check_distortion(self, d: np.ndarray | list | tuple) -> np.ndarray:
        arr = super()._check_distortion(d)
        if arr.size != 4:
            raise ValueError(
                f"EquidistantCamera (fisheye) distortion must be [k1, k2, k3, k4], "
                f"got {arr.size} values"
            )
        return arr

    def _theta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.distortion
        t2 = theta * theta
        return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _dtheta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.distortion
        t2 = theta * theta
        return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))

    @functools.cached_property
    def valid_radius(self) -> float:
        # d theta_d / d theta = 1 + 3 k1 u + 5 k2 u^2 + 7 k3 u^3 + 9 k4 u^4, u = theta^2
        theta = _first_fold(self._dtheta_d, math.pi / 2)
        return math.inf if theta >= math.pi / 2 else math.tan(theta)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        r = np.linalg.norm(xy, axis=1)
        theta = np.arctan(r)
        small = r < 1e-12
        scale = np.where(small, 1.0, self._theta_d(theta) / np.where(small, 1.0, r))
        return xy * scale[:, None]

    def undistort_normalized(self, xy_d: np.ndarray) -> np.ndarray:
        xy_d = np.asarray(xy_d, dtype=np.float64)
        out = np.full_like(xy_d, np.nan)
        finite = np.all(np.isfinite(xy_d), axis=1)
        theta_d = np.linalg.norm(xy_d[finite], axis=1)
        theta = np.minimum(theta_d, np.pi / 2 - 1e-6)
        for _ in range(_MAX_ITERS):
            f = self._theta_d(theta) - theta_d
            if np.all(np.abs(f) < _TOL):
                break
            df = self._dtheta_d(theta)
            df = np.where(np.abs(df) < 1e-12, 1e-12, df)
            theta = np.clip(theta - f / df, 0.0, np.pi / 2 - 1e-9)
        with np.errstate(invalid="ignore", over="ignore"):
            res = np.abs(self._theta_d(theta) - theta_d)
            ok = (res < _ACCEPT) & (self._dtheta_d(theta) > 0) & (theta < np.pi / 2 - 1e-6)
            small = theta_d < 1e-12
            scale = np.where(small, 1.0, np.tan(theta) / np.where(small, 1.0, theta_d))
        sub = xy_d[finite] * scale[:, None]
        sub[~ok] = np.nan
        out[finite] = sub
        return out


_KEYS = ("model", "width", "height", "fx", "fy", "cx", "cy", "distortion")


def camera_from_dict(d: Mapping[str, Any]) -> Camera:
    """Build a camera from the camera.yaml mapping (see docs/data_formats.md).

    ``model: pinhole`` with 0 distortion values (or all zero) -> PinholeCamera,
    4 or 5 -> RadTanCamera; ``model: fisheye`` with 4 -> EquidistantCamera.
    Raises ValueError naming the offending key.
    """
    if not isinstance(d, Mapping):
        raise ValueError(f"camera description must be a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_KEYS), key=str)  # YAML keys may be ints, None, ...
    if unknown:
        raise ValueError(f"unknown camera key(s) {unknown}; allowed keys are {list(_KEYS)}")
    missing = [k for k in _KEYS[1:7] if k not in d]
    if missing:
        raise ValueError(f"camera description is missing key(s) {missing}")
    model = d.get("model", "pinhole")
    if not isinstance(model, str):
        raise ValueError(f"camera model must be a string ('pinhole' or 'fisheye'), got {model!r}")
    model = model.strip().lower()
    dist = d.get("distortion", [])
    if dist is None:
        dist = []
    if not isinstance(dist, (list, tuple, np.ndarray)):
        raise ValueError(f"camera distortion must be a list of numbers, got {dist!r}")
    for v in dist:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
            raise ValueError(f"camera distortion must be a list of numbers, got {list(dist)!r}")
    args = [d[k] for k in _KEYS[1:7]]
    for j in (0, 1):  # width, height: accept 640.0 too, but nothing fractional
        if isinstance(args[j], float) and args[j].is_integer():
            args[j] = int(args[j])
    if model in ("pinhole", "radtan", "plumb_bob"):
        if len(dist) == 0 or all(float(v) == 0.0 for v in dist):
            if len(dist) not in (0, 4, 5):
                raise ValueError(
                    f"pinhole distortion must have 0, 4 or 5 values (k1 k2 p1 p2 [k3]), "
                    f"got {len(dist)}"
                )
            return PinholeCamera(*args)
        return RadTanCamera(*args, distortion=dist)
    if model in ("fisheye", "equidistant", "kannala_brandt"):
        return EquidistantCamera(*args, distortion=dist)
    raise ValueError(f"unknown camera model {model!r}; use 'pinhole' or 'fisheye'")
