"""Sensor-noise estimate and the light pre-blur the learned tracker applies to noisy frames.

The XFeat backbone's cell decisions degrade under additive noise, and a light Gaussian blur
wins them back, but costs sub-pixel precision on clean images. So a frame is blurred only
when its estimated noise is above a threshold (MODEL_CARD.md, "Noisy frames").
"""

from __future__ import annotations

import cv2
import numpy as np

# Immerkaer's operator: the difference of two Laplacians, blind to planes and ramps, so on
# white noise of std s its response has std 6 s while smooth image content nearly cancels.
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def estimate_noise(image: np.ndarray) -> float:
    """Std of additive white noise in grey levels (J. Immerkaer, 1996), robust version.

    The median absolute operator response is used instead of the mean, so that edges and
    texture inflate the estimate little.
    """
    if min(image.shape[:2]) < 3:
        return 0.0
    response = cv2.filter2D(image, cv2.CV_16S, _IMMERKAER)[1:-1, 1:-1]
    # |response| saturated at 255 (only noise above ~28 grey levels reads low): the median
    # of a 256-bin histogram is much cheaper than np.median
    magnitude = cv2.convertScaleAbs(response)
    counts = np.cumsum(cv2.calcHist([magnitude], [0], None, [256], [0, 256]).ravel())
    median = float(np.searchsorted(counts, 0.5 * counts[-1]))
    return median / (0.6745 * 6.0)


def denoise(image: np.ndarray, threshold: float | None, sigma: float) -> np.ndarray:
    """``image`` blurred by a Gaussian of ``sigma`` px if its noise estimate exceeds
    ``threshold`` grey levels (None: never), else ``image`` itself."""
    if threshold is None or sigma <= 0 or estimate_noise(image) <= threshold:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma)
