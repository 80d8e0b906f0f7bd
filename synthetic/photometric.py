"""Photometric effects: global exposure changes, sensor noise, motion blur averaging."""

from __future__ import annotations

from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

__all__ = ["ExposureCurve", "apply_photometric", "average_frames", "gaussian_noise"]


class ExposureCurve:
    """Global exposure gain over time: ``exp(v * (smooth drift + auto-exposure steps))``.

    ``variation`` is the amplitude of the log gain (0 = constant gain 1). The drift
    is a sum of slow sinusoids; the steps are sudden +-0.5 changes (over ~0.1 s)
    every 1.5-4 s, like an auto-exposure reacting.
    """

    def __init__(self, seed: int, variation: float, duration: float) -> None:
        rng = np.random.default_rng([int(seed), 31])
        self.variation = float(variation)
        k = 3
        self._amp = rng.uniform(0.3, 1.0, k)
        self._amp /= self._amp.sum() * 1.5
        self._freq = rng.uniform(0.05, 0.4, k)
        self._phase = rng.uniform(0, 2 * np.pi, k)
        times, sizes = [], []
        t = rng.uniform(0.5, 2.0)
        while t < duration + 1.0:
            times.append(t)
            sizes.append(rng.choice([-1, 1]) * rng.uniform(0.25, 0.5))
            t += rng.uniform(1.5, 4.0)
        self._step_t = np.array(times)
        self._step_a = np.array(sizes)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(times, np.float64))
        if self.variation == 0:
            return np.ones_like(t)
        drift = np.sum(self._amp * np.sin(2 * np.pi * self._freq * t[:, None] + self._phase), 1)
        steps = np.zeros_like(t)
        for t0, a in zip(self._step_t, self._step_a, strict=True):
            steps += a * np.clip((t - t0) / 0.1, 0, 1)
        # keep the accumulated steps bounded: pull back towards 0 with the mean level
        steps = np.tanh(steps)
        return np.exp(self.variation * np.clip(drift + 0.6 * steps, -1.5, 1.5))


def average_frames(frames: list[np.ndarray]) -> np.ndarray:
    """Mean of uint8 frames as float32 (motion blur = average of sub-frame renders)."""
    acc = frames[0].astype(np.float32)
    for f in frames[1:]:
        acc += f
    acc /= len(frames)
    return acc


@lru_cache(maxsize=1)
def _normal_table() -> np.ndarray:
    """The 256 quantiles of N(0, 1) at (i + 0.5) / 256: a byte -> Gaussian sample table."""
    nd = NormalDist()
    return np.array([nd.inv_cdf((i + 0.5) / 256) for i in range(256)], np.float32)


def gaussian_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    """Fast N(0, sigma) noise (float32): random bytes through the Gaussian quantile table
    (256 levels, tails cut at 2.9 sigma; faster than ``standard_normal``)."""
    n = int(np.prod(shape))
    idx = np.frombuffer(rng.bytes(n), np.uint8).reshape(shape)
    return np.take(_normal_table() * np.float32(sigma), idx)


@lru_cache(maxsize=8)
def _noise_luts(sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """byte -> positive / negative part of round(sigma * N(0, 1) quantile), uint8 LUTs."""
    q = np.rint(_normal_table().astype(np.float64) * sigma)
    q = np.clip(q, -255, 255)
    return np.maximum(q, 0).astype(np.uint8), np.maximum(-q, 0).astype(np.uint8)


def apply_photometric(
    image: np.ndarray, gain: float, noise_sigma: float, rng: np.random.Generator | None
) -> np.ndarray:
    """``clip(round(image * gain) + noise)`` as uint8 (``image`` uint8 or float32).

    The noise is N(0, ``noise_sigma``) rounded to whole grey levels (random bytes
    through a quantile table, see ``gaussian_noise``), added with saturation.
    """
    out = cv2.convertScaleAbs(image, alpha=float(gain))  # round + saturate to uint8
    if noise_sigma > 0 and rng is not None:
        pos, neg = _noise_luts(float(noise_sigma))
        idx = np.frombuffer(rng.bytes(out.size), np.uint8).reshape(out.shape)
        # one of the two parts is 0 per pixel, so two saturating steps = one clip
        out = cv2.subtract(cv2.add(out, cv2.LUT(idx, pos)), cv2.LUT(idx, neg))
    return out
