"""KLT baseline: sub-pixel shift, out-of-image points, bad input, detection."""

import cv2
import numpy as np
import pytest

from tracker.base import TrackStatus
from tracker.errors import TrackerInputError
from tracker.klt import KLTTracker
from tracker.registry import available_trackers, create_tracker


def textured(h: int = 96, w: int = 128, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.random((h // 4, w // 4)).astype(np.float32)
    img = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


def shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(
        img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )


def test_registry_names():
    assert {"klt", "transformer"} <= set(available_trackers())
    assert isinstance(create_tracker("klt"), KLTTracker)
    with pytest.raises(TrackerInputError, match="unknown tracker"):
        create_tracker("sift")


def test_klt_tracks_known_shift_subpixel():
    img = textured()
    dx, dy = 2.3, -1.6
    trk = create_tracker("klt")
    f1, f2 = trk.prepare(img), trk.prepare(shifted(img, dx, dy))
    ys, xs = np.mgrid[30:70:8, 30:100:8]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)
    out = trk.track(f1, pts, f2)
    assert out.points.dtype == np.float32 and out.status.dtype == np.uint8
    ok = out.status == TrackStatus.TRACKED
    assert ok.mean() > 0.9
    err = np.linalg.norm(out.points[ok] - (pts[ok] + [dx, dy]), axis=1)
    assert np.median(err) < 0.1
    assert np.all((out.confidence >= 0) & (out.confidence <= 1))


def test_klt_starts_from_the_motion_prior():
    """Without a pyramid, LK cannot follow a 14 px shift; started 1 px from the truth, it
    does (predicted rows that are NaN start at the point itself)."""
    img = textured()
    trk = KLTTracker(max_level=0, fb_check=False)
    f1, f2 = trk.prepare(img), trk.prepare(shifted(img, 14.0, 0.0))
    ys, xs = np.mgrid[30:70:8, 20:90:8]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)
    truth = pts + [14.0, 0.0]

    def median_err(out):
        ok = out.status == TrackStatus.TRACKED
        return np.median(np.linalg.norm(out.points[ok] - truth[ok], axis=1)) if ok.any() else 99

    assert median_err(trk.track(f1, pts, f2)) > 2.0
    prior = truth + [1.0, -0.5]
    assert median_err(trk.track(f1, pts, f2, predicted=prior)) < 0.1
    assert median_err(trk.track(f1, pts, f2, predicted=np.full_like(pts, np.nan))) > 2.0
    with pytest.raises(TrackerInputError, match="predicted"):
        trk.track(f1, pts, f2, predicted=prior[:, :1])


def test_klt_flags_points_shifted_out_of_image():
    img = textured()
    trk = KLTTracker()
    f1, f2 = trk.prepare(img), trk.prepare(shifted(img, 6.0, 0.0))
    pts = np.array([[125.0, 48.0], [126.0, 30.0], [60.0, 48.0]], np.float32)
    out = trk.track(f1, pts, f2)
    assert out.status[2] == TrackStatus.TRACKED
    assert np.all(out.status[:2] != TrackStatus.TRACKED)


def test_klt_bad_points():
    trk = KLTTracker()
    f = trk.prepare(textured())
    empty = trk.track(f, np.zeros((0, 2), np.float32), f)
    assert len(empty) == 0 and empty.points.shape == (0, 2)
    pts = np.array([[np.nan, 3.0], [np.inf, 5.0], [-20.0, 10.0], [50.0, 50.0]], np.float32)
    out = trk.track(f, pts, f)
    assert list(out.status[:3]) == [TrackStatus.INVALID] * 3
    assert out.status[3] == TrackStatus.TRACKED
    with pytest.raises(TrackerInputError, match=r"\(N, 2\)"):
        trk.track(f, np.zeros((4, 3)), f)
    with pytest.raises(TrackerInputError, match="sizes differ"):
        trk.track(f, pts, trk.prepare(textured(64, 64)))


def test_klt_bad_images():
    trk = KLTTracker()
    with pytest.raises(TrackerInputError, match="uint8"):
        trk.prepare(np.zeros((32, 32), np.float32))
    with pytest.raises(TrackerInputError, match="grey"):
        trk.prepare(np.zeros((32, 32, 3), np.uint8))


def test_klt_detect_mask_distance_spread():
    img = textured(160, 128, seed=3)
    trk = KLTTracker()
    f = trk.prepare(img)
    det = trk.detect(f, max_points=40, min_distance=10.0)
    assert 0 < len(det) <= 40
    assert np.all(np.diff(det.scores) <= 0)
    d = np.linalg.norm(det.points[:, None] - det.points[None], axis=2) + np.eye(len(det)) * 1e9
    assert d.min() >= 10.0 - 1e-3
    # even spread: both halves of the image get points
    assert (det.points[:, 1] < 80).sum() >= 10 and (det.points[:, 1] >= 80).sum() >= 10
    mask = np.zeros(img.shape, np.uint8)
    mask[:, :64] = 1
    det_m = trk.detect(f, max_points=40, mask=mask, min_distance=5.0)
    assert len(det_m) > 0 and np.all(det_m.points[:, 0] < 64.5)
    assert len(trk.detect(f, 10, mask=np.zeros(img.shape, np.uint8))) == 0
    with pytest.raises(TrackerInputError, match="mask"):
        trk.detect(f, 10, mask=np.ones((5, 5), np.uint8))
