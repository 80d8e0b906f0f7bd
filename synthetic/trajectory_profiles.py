"""Smooth camera trajectories for the textured room, one per motion profile.

Every profile is a continuous function of time (so motion blur can sample
between frames): positions follow a rounded-square loop (a superellipse of
half-size 1.9 m around the central box) or an orbit around the central box, and
the viewing direction is the path heading plus smooth "look-around" angles made
of a few sinusoids. Their frequencies are scaled so the RMS angular rate of the
look-around equals the configured ``rotation_rate``. Hand-held profiles add a
small tremor (3-8 Hz). ``stationary`` warps time so the camera stops, exactly,
for spells of 0.7-1.5 s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from geometry.so3 import make_pose
from synthetic.config import PROFILES, SyntheticConfig
from synthetic.errors import SyntheticConfigError

__all__ = ["CameraPath", "camera_path", "path_stats", "rotation_ypr"]

LOOP_HALF = 1.9  # superellipse half size of the walking loop, metres
ORBIT_RADIUS = 1.4  # orbit radius of the ``occlusion`` profile around the central box
_SUPER_N = 4


def rotation_ypr(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) world_R_camera = Ry(yaw) Rx(pitch) Rz(roll); yaw 0 looks along +z."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    o, z = np.ones_like(yaw), np.zeros_like(yaw)
    Ry = np.stack([cy, z, sy, z, o, z, -sy, z, cy], -1).reshape(-1, 3, 3)
    Rx = np.stack([o, z, z, z, cp, -sp, z, sp, cp], -1).reshape(-1, 3, 3)
    Rz = np.stack([cr, -sr, z, sr, cr, z, z, z, o], -1).reshape(-1, 3, 3)
    return Ry @ Rx @ Rz


@dataclass
class _Sines:
    """Sum of sinusoids: sum_k a_k sin(2 pi f_k t + phi_k)."""

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    @classmethod
    def random(
        cls, rng: np.random.Generator, amplitude: float, fmin: float, fmax: float, k: int = 3
    ) -> _Sines:
        a = rng.uniform(0.5, 1.0, k)
        a *= amplitude / a.sum()
        return cls(a, rng.uniform(fmin, fmax, k), rng.uniform(0, 2 * np.pi, k))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, np.float64)
        return np.sum(self.amp * np.sin(2 * np.pi * self.freq * t[..., None] + self.phase), -1)

    def rate_sq(self) -> float:
        """Mean square of the time derivative."""
        return float(np.sum((self.amp * 2 * np.pi * self.freq) ** 2) / 2)

    def scaled_time(self, factor: float) -> _Sines:
        return _Sines(self.amp, self.freq * factor, self.phase)


@lru_cache(maxsize=1)
def _loop_table() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Arc length, x, z, heading of the superellipse loop on a dense grid."""
    th = np.linspace(0.0, 2 * np.pi, 40001)
    r = LOOP_HALF / (np.cos(th) ** _SUPER_N + np.sin(th) ** _SUPER_N) ** (1 / _SUPER_N)
    x, z = r * np.cos(th), r * np.sin(th)
    seg = np.hypot(np.diff(x), np.diff(z))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    dx, dz = np.gradient(x, th), np.gradient(z, th)
    heading = np.unwrap(np.arctan2(dx, dz))
    return s, x, z, heading, float(s[-1])


def _loop(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, z, heading) at arc length ``s`` along the loop (periodic)."""
    grid, x, z, h, perimeter = _loop_table()
    sm = np.mod(s, perimeter)
    return np.interp(sm, grid, x), np.interp(sm, grid, z), np.interp(sm, grid, h)


def _time_warp(rng: np.random.Generator, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid (t, tau) of a time warp with exact stops: tau' is 1 moving, 0 stopped."""
    dt = 1e-3
    t = np.arange(0.0, duration + 2.0, dt)
    rate = np.ones_like(t)
    cursor = rng.uniform(1.0, 2.5)
    ramp = 0.3
    while cursor < t[-1]:
        stop = rng.uniform(0.7, 1.5)
        a, b = cursor, cursor + ramp  # slow down
        c, d = b + stop, b + stop + ramp  # speed up
        down = (t >= a) & (t < b)
        rate[down] = 0.5 * (1 + np.cos(np.pi * (t[down] - a) / ramp))
        rate[(t >= b) & (t < c)] = 0.0
        up = (t >= c) & (t < d)
        rate[up] = 0.5 * (1 - np.cos(np.pi * (t[up] - c) / ramp))
        cursor = d + rng.uniform(1.5, 3.5)
    tau = np.concatenate([[0.0], np.cumsum(rate[:-1] * dt)])
    return t, tau


class CameraPath:
    """A smooth trajectory: ``poses(times) -> (N, 4, 4)`` world_T_camera."""

    def __init__(
        self, profile: str, seed: int, speed: float, rotation_rate: float, duration: float = 60.0
    ) -> None:
        if profile not in PROFILES:
            raise SyntheticConfigError(
                f"unknown profile {profile!r}; use one of {sorted(PROFILES)}"
            )
        self.profile = profile
        self.speed = float(speed)
        self.rotation_rate = float(rotation_rate)
        rng = np.random.default_rng([int(seed), 21])
        self._s0 = rng.uniform(0, _loop_table()[4])
        self._dir = 1.0 if rng.random() < 0.5 else -1.0
        self._phi0 = rng.uniform(0, 2 * np.pi)
        big = {
            "fast": (1.6, 0.3),
            "rotation": (2.5, 0.35),
            "forward": (0.08, 0.05),
            "occlusion": (0.45, 0.12),
        }.get(profile, (0.9, 0.22))
        self._yaw = _Sines.random(rng, big[0], 0.03, 0.15)
        self._pitch = _Sines.random(rng, big[1], 0.04, 0.2)
        self._roll = _Sines.random(rng, 0.06 if profile != "forward" else 0.02, 0.05, 0.2)
        self._lateral = _Sines.random(rng, 0.25 if profile != "forward" else 0.0, 0.02, 0.08)
        self._height = _Sines.random(rng, 0.05 if profile == "forward" else 0.15, 0.03, 0.1)
        self._pitch_bias = rng.uniform(-0.05, 0.15)
        rms = np.sqrt(self._yaw.rate_sq() + self._pitch.rate_sq() + self._roll.rate_sq())
        factor = np.deg2rad(self.rotation_rate) / rms if rms > 0 else 0.0
        self._yaw, self._pitch, self._roll = (
            f.scaled_time(factor) for f in (self._yaw, self._pitch, self._roll)
        )
        handheld = profile in ("handheld", "stationary", "illumination", "fast", "rotation")
        self._tremor_ang = [_Sines.random(rng, 0.0015 if handheld else 0.0, 3, 8) for _ in range(3)]
        self._tremor_pos = [
            _Sines.random(rng, 0.0008 if handheld and profile != "rotation" else 0.0, 3, 8)
            for _ in range(3)
        ]
        self._warp = _time_warp(rng, duration) if profile == "stationary" else None

    def _tau(self, t: np.ndarray) -> np.ndarray:
        if self._warp is None:
            return t
        grid, tau = self._warp
        # beyond the planned duration the camera simply keeps moving (tau' = 1)
        return np.where(t <= grid[-1], np.interp(t, grid, tau), tau[-1] + (t - grid[-1]))

    def poses(self, times: np.ndarray) -> np.ndarray:
        """(N, 4, 4) world_T_camera at ``times`` (seconds from the start)."""
        t = self._tau(np.atleast_1d(np.asarray(times, np.float64)))
        y = self._height(t)
        look = self._yaw(t)
        if self.profile == "occlusion":
            phi = self._phi0 + self._dir * self.speed / ORBIT_RADIUS * t
            x, z = ORBIT_RADIUS * np.sin(phi), ORBIT_RADIUS * np.cos(phi)
            yaw = np.arctan2(-x, -z) + look
        elif self.profile == "rotation":
            x, z, heading = _loop(np.full_like(t, self._s0))
            y = np.full_like(t, self._height(0.0))
            yaw = heading + look
        else:
            s = self._s0 + self._dir * self.speed * t
            x, z, heading = _loop(s)
            if self._dir < 0:
                heading = heading + np.pi
            lat = self._lateral(t)
            x, z = x + lat * np.cos(heading), z - lat * np.sin(heading)
            yaw = heading + look
        pitch = self._pitch_bias + self._pitch(t)
        roll = self._roll(t)
        yaw = yaw + self._tremor_ang[0](t)
        pitch = pitch + self._tremor_ang[1](t)
        roll = roll + self._tremor_ang[2](t)
        pos = np.stack([x, y, z], 1) + np.stack([f(t) for f in self._tremor_pos], 1)
        return make_pose(rotation_ypr(yaw, pitch, roll), pos)


def camera_path(config: SyntheticConfig) -> CameraPath:
    """The configured profile's path (speed / rotation rate resolved from the profile)."""
    c = config.validate()
    return CameraPath(
        c.profile, c.seed, c.resolved_speed, c.resolved_rotation_rate, c.frames / c.fps + 1.0
    )


def path_stats(poses: np.ndarray, fps: float) -> dict[str, float]:
    """Path length (m), mean speed (m/s) and mean angular rate (deg/s) of a pose stack."""
    p = poses[:, :3, 3]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    R = poses[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
    ang = np.degrees(np.arccos(cos))
    n = max(len(step), 1)
    return {
        "path_length_m": float(step.sum()),
        "mean_speed_mps": float(step.sum() / n * fps),
        "mean_rotation_dps": float(ang.sum() / n * fps),
    }
