"""tracker.denoise: the noise estimate and the conditional pre-blur."""

import cv2
import numpy as np
import pytest

from tracker.denoise import denoise, estimate_noise


def _scene(seed: int = 0) -> np.ndarray:
    """A textured but smooth 240x320 image (blurred blocks)."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(40, 215, (12, 16)).astype(np.float32)
    big = cv2.resize(blocks, (320, 240), interpolation=cv2.INTER_NEAREST)
    return cv2.GaussianBlur(big, (0, 0), 3)


@pytest.mark.parametrize("std", [3.0, 6.0, 12.0])
def test_estimate_noise_recovers_the_added_std(std):
    rng = np.random.default_rng(1)
    noisy = np.clip(_scene() + rng.normal(0, std, (240, 320)), 0, 255).astype(np.uint8)
    assert estimate_noise(noisy) == pytest.approx(std, rel=0.25)


def test_estimate_noise_is_small_on_a_clean_image():
    assert estimate_noise(_scene().astype(np.uint8)) < 1.0


def test_denoise_leaves_clean_images_alone_and_blurs_noisy_ones():
    clean = _scene().astype(np.uint8)
    assert denoise(clean, 2.0, 0.6) is clean
    rng = np.random.default_rng(2)
    noisy = np.clip(clean + rng.normal(0, 8, clean.shape), 0, 255).astype(np.uint8)
    out = denoise(noisy, 2.0, 0.6)
    assert out.shape == noisy.shape and out.dtype == np.uint8
    err_before = np.abs(noisy.astype(float) - clean).mean()
    err_after = np.abs(out.astype(float) - clean).mean()
    assert err_after < 0.7 * err_before
    assert denoise(noisy, None, 0.6) is noisy  # threshold None: never
