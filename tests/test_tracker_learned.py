"""LearnedTracker through the registry with the shipped weights."""

import cv2
import numpy as np
import pytest

from tracker.base import TrackStatus, inside_image
from tracker.errors import TrackerInputError
from tracker.learned import LearnedTracker, shipped_weights
from tracker.registry import create_tracker


def textured(h=128, w=160, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.resize(
        rng.random((h // 8, w // 8)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC
    )
    img += 0.3 * cv2.resize(rng.random((h // 2, w // 2)).astype(np.float32), (w, h))
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def tracker():
    assert shipped_weights().is_file()
    return create_tracker("transformer", num_threads=1)


def test_shipped_weights_load_via_registry(tracker):
    assert isinstance(tracker, LearnedTracker)
    assert tracker.name == "transformer"


def shifted_pair(tracker, dx=5.0, dy=3.0):
    """Features of a textured image and of it shifted by (dx, dy), and a grid of points."""
    img = textured()
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    img2 = cv2.warpAffine(img, m, (160, 128), borderMode=cv2.BORDER_REFLECT)
    ys, xs = np.mgrid[24:100:12, 24:130:12]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)
    return tracker.prepare(img), tracker.prepare(img2), pts


def test_tracks_a_known_shift(tracker):
    a, b, pts = shifted_pair(tracker)
    out = tracker.track(a, pts, b)
    assert out.points.shape == pts.shape and out.status.dtype == np.uint8
    ok = out.status == TrackStatus.TRACKED
    assert ok.mean() > 0.8
    err = np.linalg.norm(out.points[ok] - (pts[ok] + [5.0, 3.0]), axis=1)
    assert np.median(err) < 3.0
    assert np.all((out.confidence >= 0) & (out.confidence <= 1))


def test_guesses_mend_matches_beyond_the_polish(tracker, monkeypatch):
    """Where the coarse match is 5 px off (beyond the polish's reach), the polish from a
    guess near the truth ends on it and its better patch match wins; NaN guesses change
    nothing, and a guess on a wrong spot loses to the right match."""
    a, b, pts = shifted_pair(tracker)
    truth = pts + [5.0, 3.0]
    run = tracker._run

    def off_by_five(*args, **kwargs):
        pos, conf, is_ocl = run(*args, **kwargs)
        return pos + np.float32([5.0, 0.0]), conf, is_ocl

    monkeypatch.setattr(tracker, "_run", off_by_five)
    wrong = tracker.track(a, pts, b)
    ok = wrong.status == TrackStatus.TRACKED
    assert ok.mean() > 0.8
    assert np.median(np.linalg.norm(wrong.points[ok] - truth[ok], axis=1)) > 3.0
    mended = tracker.track(a, pts, b, guesses=truth + 0.5)
    err = np.linalg.norm(mended.points[ok] - truth[ok], axis=1)
    assert np.mean(err < 0.5) > 0.9
    unguessed = tracker.track(a, pts, b, guesses=np.full_like(pts, np.nan))
    np.testing.assert_array_equal(unguessed.points, wrong.points)
    monkeypatch.setattr(tracker, "_run", run)
    right = tracker.track(a, pts, b)
    decoy = tracker.track(a, pts, b, guesses=truth + [8.0, 0.0])
    ok = right.status == TrackStatus.TRACKED
    kept = np.linalg.norm(decoy.points[ok] - right.points[ok], axis=1) < 1e-3
    assert kept.mean() > 0.9
    with pytest.raises(TrackerInputError, match="guesses"):
        tracker.track(a, pts, b, guesses=pts[:3])


def test_motion_prior_bounds_the_search(tracker):
    """A prior at the truth keeps the tracks; a prior 56 px off leaves no point at its true
    match: each lands within search_radius of its prior or is rejected."""
    a, b, pts = shifted_pair(tracker)
    truth = pts + [5.0, 3.0]
    good = tracker.track(a, pts, b, predicted=truth)
    ok = good.status == TrackStatus.TRACKED
    assert ok.mean() > 0.8
    assert np.median(np.linalg.norm(good.points[ok] - truth[ok], axis=1)) < 3.0
    off = truth + [56.0, 0.0]
    bad = tracker.track(a, pts, b, predicted=off)
    kept = bad.status == TrackStatus.TRACKED
    radius = tracker.config.search_radius
    refine = tracker.config.refine.max_shift
    assert (np.linalg.norm(bad.points[kept] - off[kept], axis=1) <= radius + refine + 1e-3).all()
    with pytest.raises(TrackerInputError, match="predicted"):
        tracker.track(a, pts, b, predicted=truth[:3])


def test_bad_points_never_crash(tracker):
    f = tracker.prepare(textured())
    empty = tracker.track(f, np.zeros((0, 2), np.float32), f)
    assert len(empty) == 0 and empty.points.shape == (0, 2)
    pts = np.array(
        [[np.nan, 1.0], [np.inf, 2.0], [500.0, 10.0], [-3.0, 5.0], [40.0, 40.0]], np.float32
    )
    out = tracker.track(f, pts, f)
    assert list(out.status[:4]) == [TrackStatus.INVALID] * 4
    assert out.status[4] == TrackStatus.TRACKED
    assert np.isnan(out.points[:4]).all()
    only_bad = tracker.track(f, pts[:2], f)
    assert (only_bad.status == TrackStatus.INVALID).all()
    with pytest.raises(TrackerInputError, match=r"\(N, 2\)"):
        tracker.track(f, np.zeros((3,), np.float32), f)


def test_image_of_another_size_than_its_features(tracker):
    f = tracker.prepare(textured())
    f.image = textured(96, 128)
    f.shape = (96, 128)
    with pytest.raises(TrackerInputError, match="do not match its features"):
        tracker.track(f, np.zeros((1, 2), np.float32), f)
    with pytest.raises(TrackerInputError, match="LearnedFeatures"):
        tracker.track(create_tracker("klt").prepare(textured()), np.zeros((1, 2)), f)


def test_different_image_sizes_track(tracker):
    a, b = tracker.prepare(textured()), tracker.prepare(textured(96, 120))
    out = tracker.track(a, np.array([[50.0, 50.0]], np.float32), b)
    assert out.status.shape == (1,)


def test_forward_backward_check_flags(tracker):
    img = textured()
    fb = LearnedTracker(fb_check=True, fb_threshold=6.0)
    a = fb.prepare(img)
    noise = fb.prepare(np.random.default_rng(3).integers(0, 255, img.shape, np.uint8))
    pts = np.stack(np.meshgrid(np.arange(20, 140, 20), np.arange(20, 110, 20)), -1)
    pts = pts.reshape(-1, 2).astype(np.float32)
    same = fb.track(a, pts, a)
    assert (same.status == TrackStatus.TRACKED).mean() > 0.75
    other = fb.track(a, pts, noise)
    assert (other.status != TrackStatus.TRACKED).mean() > 0.5
    assert (other.status == TrackStatus.FB_FAILED).any()


def test_detect_mask_distance_spread(tracker):
    f = tracker.prepare(textured(seed=5))
    det = tracker.detect(f, max_points=30, min_distance=10.0)
    assert 0 < len(det) <= 30
    assert np.all(np.diff(det.scores) <= 0)
    d = np.linalg.norm(det.points[:, None] - det.points[None], axis=2) + np.eye(len(det)) * 1e9
    assert d.min() >= 10.0 - 1e-3
    mask = np.zeros((128, 160), np.uint8)
    mask[64:, :] = 255
    det_m = tracker.detect(f, max_points=30, mask=mask)
    assert len(det_m) > 0 and (det_m.points[:, 1] >= 63.5).all()
    assert len(tracker.detect(f, 0)) == 0


def test_fine_stage_runs_and_caches_maps():
    trk = LearnedTracker(use_fine=True)
    img = textured()
    a, b = trk.prepare(img), trk.prepare(np.roll(img, 2, axis=1))
    pts = np.array([[40.0, 40.0], [80.5, 60.25]], np.float32)
    out = trk.track(a, pts, b)
    assert a.fine_map is not None and b.fine_map is not None
    assert b.tokens is not None  # image-2 tokens cached per frame
    again = trk.track(a, pts, b)
    np.testing.assert_array_equal(out.points, again.points)
    assert np.isfinite(out.points).all()


def test_tracker_equals_the_training_model_path():
    """LearnedTracker's inference path (unit maps once per frame, inference coarse head,
    fused backbone) gives the outputs of the plain modules' training path."""
    import torch

    from tracker.learned import load_tracker_modules

    trk = LearnedTracker(use_fine=True, photometric_refine=False, fb_check=False)
    backbone, model, _ = load_tracker_modules(shipped_weights())  # unfused, as trained
    img = textured(seed=2)
    img2 = cv2.warpAffine(img, np.float32([[1, 0.02, 3.3], [-0.02, 1, 1.7]]), (160, 128))
    ys, xs = np.mgrid[16:112:8, 16:144:8]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)
    out = trk.track(trk.prepare(img), pts, trk.prepare(img2))
    with torch.no_grad():
        f1, f2 = (backbone(torch.from_numpy(i).float()[None, None] / 255) for i in (img, img2))
        ref = model(f1.feats, torch.from_numpy(pts)[None], f2.feats, f1.fine, f2.fine)
    ref_pts = ref["fine"][0].numpy()
    inside = inside_image(ref_pts, (128, 160))
    ref_low = ref["confidence"][0].numpy() < trk.config.min_confidence
    tracked = out.status == TrackStatus.TRACKED
    np.testing.assert_array_equal(tracked, ~ref["is_ocl"][0].numpy() & ~ref_low & inside)
    assert tracked.mean() > 0.5
    np.testing.assert_allclose(out.points[tracked], ref_pts[tracked], atol=1e-3)  # px
    np.testing.assert_allclose(out.confidence, ref["confidence"][0].numpy(), atol=1e-4)


@pytest.mark.slow
def test_compiled_attention_tracks_like_eager():
    """LearnedConfig.compile (torch.compile, ~20 s here): same statuses, positions to 1e-3 px."""
    compiled = LearnedTracker(compile=True, fb_check=True)
    eager = LearnedTracker(fb_check=True)
    img = textured(seed=4)
    img2 = cv2.warpAffine(img, np.float32([[1, 0.03, 2.2], [-0.03, 1, -1.4]]), (160, 128))
    ys, xs = np.mgrid[12:120:9, 12:150:9]
    pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)
    for n in (len(pts), 40):  # the query count stays dynamic: no recompilation error
        a = eager.track(eager.prepare(img), pts[:n], eager.prepare(img2))
        b = compiled.track(compiled.prepare(img), pts[:n], compiled.prepare(img2))
        np.testing.assert_array_equal(a.status, b.status)
        ok = a.status == TrackStatus.TRACKED
        assert ok.mean() > 0.5
        np.testing.assert_allclose(b.points[ok], a.points[ok], atol=1e-3)


def test_compile_failure_is_a_tracker_error(monkeypatch):
    import torch

    from tracker.errors import TrackerError

    def broken(module, **kwargs):
        def run(*args):
            raise RuntimeError("no C++ compiler")

        return run

    monkeypatch.setattr(torch, "compile", broken)
    with pytest.raises(TrackerError, match="torch.compile failed.*no C.. compiler"):
        LearnedTracker(compile=True)


def test_refine_settings_as_a_dict_and_a_noisy_frame_is_blurred():
    from tracker.refine import RefineConfig

    trk = LearnedTracker(refine={"max_shift": 5.0})  # as JSON tracker options pass it
    assert trk.config.refine == RefineConfig(max_shift=5.0)
    with pytest.raises(TrackerInputError, match="refine"):
        LearnedTracker(refine={"no_such_field": 1})
    image = textured()
    noisy = np.clip(image + np.random.default_rng(0).normal(0, 10, image.shape), 0, 255)
    noisy = noisy.astype(np.uint8)
    assert np.array_equal(trk.prepare(image).image, image)  # clean: left alone
    assert not np.array_equal(trk.prepare(noisy).image, noisy)  # denoised before the backbone
