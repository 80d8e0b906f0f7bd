"""Photometric refinement: polishes a close prediction, never replaces a far one."""

import cv2
import numpy as np

from tracker.refine import (
    PatchCache,
    RefineConfig,
    affine_match_score,
    brightness_map,
    refine_affine,
    refine_positions,
)


def _textured_pair(shift=(3.3, -2.7), size=(160, 200)):
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.uniform(0, 255, size).astype(np.float32), (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    m = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    image2 = cv2.warpAffine(base, m, size[::-1], flags=cv2.INTER_CUBIC)
    return base.astype(np.uint8), image2.astype(np.uint8), np.float32(shift)


def test_close_prediction_is_refined_to_subpixel():
    image1, image2, shift = _textured_pair()
    rng = np.random.default_rng(1)
    points = rng.uniform(30, 120, (50, 2)).astype(np.float32)
    truth = points + shift
    predicted = truth + rng.uniform(-1.2, 1.2, truth.shape).astype(np.float32)
    refined, accepted = refine_positions(image1, points, image2, predicted)
    assert accepted.mean() > 0.9
    err = np.linalg.norm(refined[accepted] - truth[accepted], axis=1)
    assert np.median(err) < 0.1
    assert np.median(np.linalg.norm(predicted - truth, axis=1)) > 0.5  # it really improved


def test_far_prediction_is_kept_and_empty_input_is_empty():
    image1, image2, shift = _textured_pair()
    points = np.float32([[80, 80]])
    predicted = points + shift + np.float32([12.0, 0.0])
    refined, accepted = refine_positions(image1, points, image2, predicted, RefineConfig())
    if not accepted[0]:
        np.testing.assert_array_equal(refined, predicted)
    else:  # accepted only within max_shift of the prediction
        assert np.linalg.norm(refined - predicted) <= RefineConfig().max_shift
    out, ok = refine_positions(image1, np.zeros((0, 2), np.float32), image2, np.zeros((0, 2)))
    assert out.shape == (0, 2) and ok.shape == (0,)


def test_exposure_change_is_compensated():
    image1, image2, shift = _textured_pair()
    darker = np.clip(image2.astype(np.float32) * 0.45 + 12, 0, 255).astype(np.uint8)
    rng = np.random.default_rng(2)
    points = rng.uniform(30, 120, (60, 2)).astype(np.float32)
    truth = points + shift
    predicted = truth + rng.uniform(-1.2, 1.2, truth.shape).astype(np.float32)
    a, b = brightness_map(image1, points, darker, predicted, 15)
    assert abs(a - 1 / 0.45) < 0.25  # image1 ~ a * darker + b
    assert abs(a * darker.mean() + b - image1.mean()) < 3.0

    def median_error(compensate):
        config = RefineConfig(compensate_brightness=compensate)
        refined, accepted = refine_positions(image1, points, darker, predicted, config)
        return np.median(np.linalg.norm(refined - truth, axis=1)), accepted.mean()

    err_on, acc_on = median_error(True)
    err_off, acc_off = median_error(False)
    assert acc_on > 0.9 and err_on < 0.1
    assert err_on < err_off or acc_on > acc_off  # the plain LK is hurt by the gain change
    # the same exposure at exact correspondences: no mapping
    assert brightness_map(image1, points, image2, truth, 15) is None


def _rotated_scaled_pair(angle_deg=10.0, scale=1.12, shift=(4.3, -2.1), size=(240, 320)):
    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.uniform(0, 255, size).astype(np.float32), (0, 0), 2.0)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    c, s = np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg))
    a = scale * np.array([[c, -s], [s, c]])
    centre = np.array([size[1] / 2, size[0] / 2])
    t = np.array(shift) + centre - a @ centre
    m = np.hstack([a, t[:, None]]).astype(np.float32)
    image2 = cv2.warpAffine(base, m, size[::-1], flags=cv2.INTER_CUBIC)
    return base.astype(np.uint8), image2.astype(np.uint8), m


def _rotated_scaled_points(seed: int, n: int):
    """The rotated and scaled pair, ``n`` points in image 1 and their true matches."""
    image1, image2, m = _rotated_scaled_pair()
    rng = np.random.default_rng(seed)
    points = rng.uniform(60, 180, (n, 2)).astype(np.float32)
    return image1, image2, points, points @ m[:, :2].T + m[:, 2], rng


def test_affine_step_follows_a_rotated_and_scaled_patch():
    image1, image2, points, truth, rng = _rotated_scaled_points(4, 200)
    predicted = truth + rng.uniform(-1.2, 1.2, truth.shape).astype(np.float32)

    def median_error(config):
        refined, accepted = refine_positions(image1, points, image2, predicted, config)
        assert accepted.mean() > 0.9
        return np.median(np.linalg.norm(refined - truth, axis=1))

    translation_only = median_error(RefineConfig(affine_window=None))
    with_affine = median_error(RefineConfig())
    assert translation_only > 0.2  # the rotation / scale biases a translation-only window
    assert with_affine < 0.05 and with_affine < translation_only / 5
    refined, ok = refine_affine(image1, points, image2, predicted, 15)
    assert ok.mean() > 0.9
    assert np.median(np.linalg.norm(refined[ok] - truth[ok], axis=1)) < 0.05


def test_affine_step_keeps_the_prediction_where_there_is_no_texture():
    flat = np.full((100, 100), 128, np.uint8)
    points = np.float32([[50, 50], [30, 60]])
    predicted = points + 1.5
    refined, ok = refine_affine(flat, points, flat, predicted, 21)
    assert not ok.any()
    np.testing.assert_array_equal(refined, predicted)
    out, ok = refine_affine(flat, np.zeros((0, 2)), flat, np.zeros((0, 2)), 21)
    assert out.shape == (0, 2) and ok.shape == (0,)


def test_affine_match_score_prefers_the_true_match_of_a_rotated_and_scaled_patch():
    image1, image2, points, truth, rng = _rotated_scaled_points(5, 100)
    near = truth + rng.uniform(-0.8, 0.8, truth.shape).astype(np.float32)
    wrong = truth + np.float32([3.0, -2.0])  # a match a few px off: scored where it is
    at_truth = affine_match_score(image1, points, image2, near, 21)
    at_wrong = affine_match_score(image1, points, image2, wrong, 21)
    assert np.median(at_truth) > 0.97  # the warp undoes the rotation and scale
    assert (at_truth > at_wrong).mean() > 0.9
    flat = np.full((100, 100), 128, np.uint8)
    np.testing.assert_array_equal(affine_match_score(flat, points[:2], flat, points[:2], 21), -1)
    assert affine_match_score(flat, np.zeros((0, 2)), flat, np.zeros((0, 2)), 21).shape == (0,)


def test_patch_cache_gives_the_uncached_results_across_calls():
    """A PatchCache serves image 1's patches to later calls with other point subsets (and
    repeated points), with results equal to the uncached ones; another image 1 or window is
    computed afresh, and a full cache starts over."""
    image1, image2, points, truth, rng = _rotated_scaled_points(5, 120)
    predicted = truth + rng.uniform(-1.0, 1.0, truth.shape).astype(np.float32)
    for max_points in (PatchCache.max_points, 50):
        cache = PatchCache()
        cache.max_points = max_points
        for rows in (np.arange(0, 80), np.arange(40, 120), np.r_[0:10, 0:10, 100:120]):
            p1, p2 = points[rows], predicted[rows]
            expected = refine_affine(image1, p1, image2, p2, 21)
            got = refine_affine(image1, p1, image2, p2, 21, cache=cache)
            for e, g in zip(expected, got, strict=True):
                np.testing.assert_array_equal(e, g)
            np.testing.assert_array_equal(
                affine_match_score(image1, p1, image2, p2, 21),
                affine_match_score(image1, p1, image2, p2, 21, cache=cache),
            )
    other = image1.copy()  # equal pixels, another image: not served
    assert cache.serves(image1, 21) and not cache.serves(other, 21)
    assert not cache.serves(image1, 15)
    np.testing.assert_array_equal(
        refine_positions(other, points, image2, predicted, RefineConfig(), cache)[0],
        refine_positions(other, points, image2, predicted, RefineConfig())[0],
    )
