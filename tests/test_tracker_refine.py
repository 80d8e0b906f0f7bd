"""Photometric refinement: polishes a close prediction, never replaces a far one."""

import cv2
import numpy as np

from tracker.refine import RefineConfig, brightness_map, refine_positions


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
