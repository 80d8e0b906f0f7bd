"""Photometric sub-pixel refinement of predicted positions (Lucas-Kanade from a prior).

The learned tracker finds the right 8x8 cell and a position inside it to about a
pixel; image gradients can do better than that locally. Starting from each
prediction, a short Lucas-Kanade iteration on the raw images moves the point to
the photometric optimum; a refinement is kept only where it converged and stayed
within ``max_shift`` px of the prediction, so LK can polish a match but never
replace the learned decision (cell, OCL) with its own.

Lucas-Kanade assumes constant brightness; between frames far apart (an anchor and the
current frame) exposure may change by 2x. So image 2 is first mapped to image 1's
brightness by one gain and bias, fitted robustly to the mean intensities of the windows
around the correspondences themselves (not to whole-image statistics, which change with
the content).

A translation-only window is biased when the patch rotates, scales or shears, and it does
across an anchor gap of many frames. So the translation result is refined once more by an
affine Lucas-Kanade step on a larger window (`refine_affine`: Shi & Tomasi's affine model,
solved inverse-compositionally as in Baker & Matthews, with the patch's brightness offset
projected out).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class RefineConfig:
    """Settings of the photometric refinement; the defaults work."""

    # LK window side (px): across an anchor gap the patch deforms, and a small window
    # follows it better (docs/design_decisions.md)
    window: int = 11
    levels: int = 1  # pyramid levels above the full resolution (prior is already close)
    iterations: int = 20  # LK iterations per pyramid level, at most
    max_shift: float = 3.0  # px: a larger move from the prediction is rejected
    max_error: float = 30.0  # mean absolute patch difference (grey levels) above this -> keep
    compensate_brightness: bool = True  # map image 2 to image 1's gain / bias before LK
    # then an affine LK on a larger window from the translation result (None = off): the
    # patch's shear / scale across an anchor gap is modelled instead of absorbed as error
    affine_window: int | None = 21
    affine_iterations: int = 10  # Gauss-Newton iterations of the affine fit, at most


def brightness_map(
    image1: np.ndarray, points1: np.ndarray, image2: np.ndarray, points2: np.ndarray, window: int
) -> tuple[float, float] | None:
    """Gain and bias (a, b) with image1 ~ a * image2 + b at the correspondences, from the mean
    intensity of a ``window`` box around each; None when too few points or no change."""
    if len(points1) < 8:
        return None
    k = (int(window), int(window))

    def box_means(image, pts):
        means = cv2.blur(image.astype(np.float32), k)
        h, w = image.shape[:2]
        xy = np.rint(pts).astype(np.int64)
        ok = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
        out = np.full(len(pts), np.nan, np.float32)
        out[ok] = means[xy[ok, 1], xy[ok, 0]]
        return out

    m1, m2 = box_means(image1, points1), box_means(image2, points2)
    ok = np.isfinite(m1) & np.isfinite(m2)
    for _ in range(2):  # least squares, then again without the worst residuals
        if ok.sum() < 8 or np.ptp(m2[ok]) < 1.0:
            return None
        # reduced major axis: both sides are noisy, least squares would shrink the gain
        a = float(np.std(m1[ok]) / max(np.std(m2[ok]), 1e-6))
        b = float(np.mean(m1[ok]) - a * np.mean(m2[ok]))
        resid = np.abs(m1 - (a * m2 + b))
        mad = float(np.median(resid[ok])) + 1e-3
        ok &= resid <= 3.0 * mad
    if not (0.2 <= a <= 5.0) or (abs(a - 1.0) < 0.03 and abs(b) < 3.0):
        return None
    return float(a), float(b)


def refine_positions(
    image1: np.ndarray,
    points1: np.ndarray,
    image2: np.ndarray,
    predicted: np.ndarray,
    config: RefineConfig | None = None,
    cache: PatchCache | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine ``predicted`` (N,2) positions in ``image2`` of ``points1`` in ``image1``.

    Returns the refined positions (float32, a copy) and a bool mask of the points
    whose refinement was accepted; the others keep their predicted position. ``cache``
    keeps the affine step's image-1 patches for the next call with the same ``image1``.
    """
    config = config or RefineConfig()
    refined = np.array(predicted, dtype=np.float32, copy=True).reshape(-1, 2)
    n = len(refined)
    accepted = np.zeros(n, bool)
    if n == 0 or image1.shape[:2] != image2.shape[:2]:  # LK needs one image size
        return refined, accepted
    if config.compensate_brightness:
        gain = brightness_map(image1, points1.reshape(-1, 2), image2, refined, config.window)
        if gain is not None:
            mapped = image2.astype(np.float32) * gain[0] + (gain[1] + 0.5)
            image2 = np.clip(mapped, 0, 255).astype(np.uint8)
    p1 = np.ascontiguousarray(points1, dtype=np.float32).reshape(-1, 1, 2)
    p2 = refined.reshape(-1, 1, 2).copy()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, config.iterations, 0.01)
    out, status, error = cv2.calcOpticalFlowPyrLK(
        image1,
        image2,
        p1,
        p2,
        winSize=(config.window, config.window),
        maxLevel=config.levels,
        criteria=criteria,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    out = out.reshape(-1, 2)
    shift = np.linalg.norm(out - refined, axis=1)
    accepted = (
        (status.ravel() == 1)
        & np.isfinite(out).all(axis=1)
        & (shift <= config.max_shift)
        & (error.ravel() <= config.max_error)
    )
    refined[accepted] = out[accepted]
    if config.affine_window:
        idx = np.flatnonzero(accepted)
        window, iterations = config.affine_window, config.affine_iterations
        pos, ok = refine_affine(image1, p1[idx, 0], image2, refined[idx], window, iterations, cache)
        prior = np.asarray(predicted, np.float32).reshape(-1, 2)[idx]
        ok &= np.linalg.norm(pos - prior, axis=1) <= config.max_shift
        refined[idx[ok]] = pos[ok]
    return refined, accepted


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``image`` (H, W) float32 bilinearly sampled at ``x``, ``y`` (N, M) each, N < 32767 ->
    (N, M); border pixels repeat outside the image."""
    return cv2.remap(image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def refine_affine(
    image1: np.ndarray,
    points1: np.ndarray,
    image2: np.ndarray,
    predicted: np.ndarray,
    window: int,
    iterations: int = 10,
    cache: PatchCache | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Affine Lucas-Kanade (inverse compositional, bias projected out) from ``predicted``.

    Each point's ``window`` x ``window`` patch in ``image1`` (Gaussian-weighted) is matched
    in ``image2`` by an affine warp that starts as the pure translation to ``predicted``;
    the patch's own brightness offset is projected out. Returns the refined centres
    (float32) and a mask of the points that converged to a well-conditioned, moderate warp
    (the others keep their prediction).
    """
    fit = _affine_fit(image1, points1, image2, predicted, window, iterations, cache=cache)
    return fit.centres, fit.ok


def affine_match_score(
    image1: np.ndarray,
    points1: np.ndarray,
    image2: np.ndarray,
    points2: np.ndarray,
    window: int,
    iterations: int = 10,
    cache: PatchCache | None = None,
) -> np.ndarray:
    """How well each ``points2`` in ``image2`` matches its ``points1`` in ``image1``: the
    Gaussian-weighted normalised cross-correlation (-1..1) of the ``window`` patch and
    ``image2`` under the affine warp centred on ``points2`` that fits best (the 2x2 part
    fitted as in `refine_affine`, the centre held); -1 where that fit fails. Unlike a square
    patch's correlation it is not lowered by the rotation, scale or shear a patch undergoes
    across many frames, and unlike a full fit it scores ``points2`` itself, not where a
    fit from it would end."""
    fit = _affine_fit(
        image1,
        points1,
        image2,
        points2,
        window,
        iterations,
        with_warped=True,
        fix_translation=True,
        cache=cache,
    )
    if len(fit.centres) == 0:
        return np.zeros(0)
    x = fit.template - (fit.template * fit.weight).sum(-1, keepdims=True)
    y = fit.warped - (fit.warped * fit.weight).sum(-1, keepdims=True)
    den = np.sqrt((fit.weight * x * x).sum(-1) * (fit.weight * y * y).sum(-1))
    ncc = (fit.weight * x * y).sum(-1) / np.maximum(den, 1e-12)
    return np.where(fit.ok & (den > 0), ncc, -1.0)


class PatchCache:
    """Image 1's patches for the affine fit, kept by point across calls.

    The inverse-compositional fit's per-patch work (the template, its steepest-descent
    images and Hessian: half the fit's time) depends on image 1 and the point only, so
    while image 1 stays the same (an anchor frame, for many frames) it is done once per
    point. A cache serves the first image (by identity: do not modify it in place) and
    window it is used with; calls with others compute afresh.
    """

    max_points = 8192  # forget everything past this many (memory ~13 kB a point at 21 px)

    def __init__(self) -> None:
        self._image: np.ndarray | None = None
        self._window: int | None = None
        self._keys = np.zeros(0, np.int64)  # sorted; the float32 bits of x and y
        self._arrays: tuple[np.ndarray, ...] = ()

    def serves(self, image1: np.ndarray, window: int) -> bool:
        """Whether the cache holds (or will hold) patches of ``image1`` at ``window``."""
        if self._image is None:
            self._image, self._window = image1, int(window)
        return image1 is self._image and int(window) == self._window

    def get(self, points: np.ndarray, compute) -> tuple[np.ndarray, ...]:
        """The arrays ``compute(points)`` returns (each indexed by point first), made by
        ``compute`` only for the points not seen before."""
        points = np.ascontiguousarray(points, np.float32).reshape(-1, 2)
        keys = points.view(np.int64).ravel()
        rows = self._rows(keys)
        missing = rows < 0
        if missing.any():
            if len(self._keys) + missing.sum() > self.max_points:
                self._keys, self._arrays = self._keys[:0], ()
                missing[:] = True
            new_keys, first = np.unique(keys[missing], return_index=True)
            new = compute(points[missing][first])
            old = self._arrays or tuple(a[:0] for a in new)
            merged = np.concatenate([self._keys, new_keys])
            order = np.argsort(merged, kind="stable")
            self._keys = merged[order]
            self._arrays = tuple(
                np.concatenate([o, a])[order] for o, a in zip(old, new, strict=True)
            )
            rows = self._rows(keys)
        return tuple(a[rows] for a in self._arrays)

    def _rows(self, keys: np.ndarray) -> np.ndarray:
        """Row of each key in the cache, -1 where absent."""
        if not len(self._keys):
            return np.full(len(keys), -1)
        pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        return np.where(self._keys[pos] == keys, pos, -1)


@dataclass
class _AffineFit:
    centres: np.ndarray  # (N, 2) float32: refined where ok, else the start
    ok: np.ndarray  # (N,) converged to a well-conditioned, moderate warp
    template: np.ndarray  # (N, M) image 1's patch
    warped: np.ndarray | None  # (N, M) image 2 under the final warp (zero where not ok)
    weight: np.ndarray  # (1, M) Gaussian weights, summing to 1


def _affine_fit(
    image1: np.ndarray,
    points1: np.ndarray,
    image2: np.ndarray,
    predicted: np.ndarray,
    window: int,
    iterations: int,
    with_warped: bool = False,
    fix_translation: bool = False,
    cache: PatchCache | None = None,
) -> _AffineFit:
    p1 = np.asarray(points1, np.float32).reshape(-1, 2)
    p2 = np.array(predicted, np.float32, copy=True).reshape(-1, 2)
    if len(p1) == 0:
        empty = np.zeros((0, int(window) ** 2), np.float32)
        return _AffineFit(p2, np.zeros(0, bool), empty, empty, np.ones((1, 1), np.float32))
    r = (int(window) - 1) / 2.0
    g = np.linspace(-r, r, int(window), dtype=np.float32)
    ox, oy = (v.ravel()[None] for v in np.meshgrid(g, g))  # (1, M) template coordinates
    sigma = max(r, 1.0) * 0.75  # Gaussian weights: the centre counts most
    weight = np.exp(-(ox**2 + oy**2) / (2 * sigma**2)).astype(np.float32)
    weight /= weight.sum()

    def templates(points: np.ndarray) -> tuple[np.ndarray, ...]:
        return _templates(image1, points, ox, oy, weight)

    usable = cache is not None and cache.serves(image1, window)
    template, sd_w, hessian, ok = cache.get(p1, templates) if usable else templates(p1)
    if fix_translation:  # solve for the 2x2 part only: the translation increment stays 0
        h_inv = np.zeros_like(hessian)
        h_inv[:, :4, :4] = np.linalg.inv(hessian[:, :4, :4])
    else:
        h_inv = np.linalg.inv(hessian)
    img2 = image2.astype(np.float32)
    # px moved per step: by the centre, or (translation fixed) by the patch's rim
    rim = r if fix_translation else None
    a, t, step = _gauss_newton(img2, template, sd_w, h_inv, p2, ox, oy, iterations, rim)
    singular = np.linalg.svd(a, compute_uv=False)
    ok &= np.isfinite(a).all(axis=(1, 2)) & np.isfinite(t).all(axis=1) & (step < 0.05)
    ok &= (singular[:, 0] < 1.5) & (singular[:, 1] > 1 / 1.5)
    p2[ok] = t[ok]
    warped = None
    if with_warped:
        warped = np.zeros_like(template)
        if ok.any():
            x, y = (np.empty((int(ok.sum()), template.shape[1]), np.float32) for _ in "xy")
            warped[ok] = _sample(img2, *_warp(a[ok], t[ok], ox, oy, x, y))
    return _AffineFit(p2, ok, template, warped, weight)


def _templates(
    image1: np.ndarray,
    p1: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    weight: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each point's patch in image 1 (N, M), its weighted steepest-descent images (N, 6, M),
    the Gauss-Newton Hessians (N, 6, 6; identity where untextured) and a mask of the
    textured patches."""
    img1 = image1.astype(np.float32)
    grad = [cv2.Sobel(img1, cv2.CV_32F, dx, 1 - dx, ksize=3) / 8.0 for dx in (1, 0)]
    at1 = p1[:, :1] + ox, p1[:, 1:] + oy
    template, gx, gy = (_sample(image, *at1) for image in (img1, *grad))
    sd = np.empty((len(p1), 6, ox.shape[1]), np.float32)
    for i, (g_img, offset) in enumerate(((gx, ox), (gx, oy), (gy, ox), (gy, oy))):
        np.multiply(g_img, offset, out=sd[:, i])
    sd[:, 4], sd[:, 5] = gx, gy
    sd_w = np.multiply(sd, weight)
    sd -= sd_w.sum(-1, keepdims=True)  # project out the patch's brightness offset
    np.multiply(sd, weight, out=sd_w)
    hessian = sd_w @ sd.transpose(0, 2, 1)
    ok = np.linalg.eigvalsh(hessian[:, 4:, 4:])[:, 0] > 1e-2  # textured (translation block)
    hessian[~ok] = np.eye(6)
    return template, sd_w, hessian, ok


def _gauss_newton(
    img2: np.ndarray,
    template: np.ndarray,
    sd_w: np.ndarray,
    h_inv: np.ndarray,
    start: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    iterations: int,
    rim: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse-compositional iterations from the pure translations to ``start``: each point's
    2x2 part ``a`` (N, 2, 2), centre ``t`` (N, 2) and last step (px; the centre's, or with
    ``rim`` the patch rim's)."""
    n = len(start)
    a = np.tile(np.eye(2, dtype=np.float32), (n, 1, 1))  # image2 point = a @ offset + t
    t = start.copy()
    step = np.full(n, np.inf, np.float32)
    # The points still moving are rows of a block of the per-point arrays. The block is
    # compacted only when at most half of it still moves: copying it each time a point
    # stops cost more than iterating the stopped ones, whose results are discarded (and
    # whose arithmetic may overflow where a fit diverged: hence the errstate).
    block = np.arange(n)
    block_sd_w, block_h_inv, block_template = sd_w, h_inv, template
    moving = np.ones(n, bool)  # over the block
    xs, ys = np.empty_like(template), np.empty_like(template)  # image-2 sample positions
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(iterations):
            k = len(block)
            aa, tt = a[block], t[block]
            x, y = _warp(aa, tt, ox, oy, xs[:k], ys[:k])
            err = _sample(img2, x, y) - block_template
            dp = (block_h_inv @ (block_sd_w @ err[..., None]))[..., 0]
            # compose with the inverse of the increment: a <- a B^-1, t <- t - a B^-1 b
            b00, b01, b10, b11 = 1 + dp[:, 0], dp[:, 1], dp[:, 2], 1 + dp[:, 3]
            b_inv = np.stack([[b11, -b01], [-b10, b00]]).transpose(2, 0, 1)
            aa = aa @ (b_inv / (b00 * b11 - b01 * b10)[:, None, None])
            rows = block[moving]
            a[rows], t[rows] = aa[moving], (tt - (aa @ dp[:, 4:, None])[..., 0])[moving]
            moved = np.linalg.norm(dp[:, :4] * rim if rim is not None else dp[:, 4:], axis=1)
            step[rows] = moved[moving]
            moving &= moved >= 0.01
            if not moving.any():
                break
            if moving.sum() <= k // 2:
                block = block[moving]
                block_sd_w, block_h_inv = block_sd_w[moving], block_h_inv[moving]
                block_template = block_template[moving]
                moving = np.ones(len(block), bool)
    return a, t, step


def _warp(
    a: np.ndarray, t: np.ndarray, ox: np.ndarray, oy: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Image-2 coordinates ``x``, ``y`` (N, M; written in place) of the template offsets
    (ox, oy) under p -> a p + t."""
    for row, out in ((0, x), (1, y)):
        np.multiply(a[:, row, :1], ox, out=out)
        out += a[:, row, 1:] * oy
        out += t[:, row : row + 1]
    return x, y
