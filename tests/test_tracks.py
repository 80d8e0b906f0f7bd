"""Track table and re-detection logic."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.klt import KLTTracker
from vo_front.redetect import RedetectConfig, detection_mask, redetect, spread_select
from vo_front.tracks import EndedTracks, EndReason, TrackTable


def _texture(h: int = 120, w: int = 160, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (h // 4, w // 4)).astype(np.uint8)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST)
    return cv2.GaussianBlur(img, (3, 3), 0)


def test_ids_persist_and_are_never_reused():
    t = TrackTable(max_history=4)
    ids = t.add(np.array([[1, 1], [2, 2], [3, 3]], np.float32))
    assert ids.tolist() == [0, 1, 2]
    assert t.is_new.all() and t.age.tolist() == [1, 1, 1]
    t.move(t.points + 1)
    assert t.ids.tolist() == [0, 1, 2]
    assert t.age.tolist() == [2, 2, 2] and not t.is_new.any()
    np.testing.assert_allclose(t.velocity, 1.0)
    gone = t.end(np.array([False, True, False]), EndReason.OCCLUDED)
    assert gone.ids.tolist() == [1] and gone.reason.tolist() == ["occluded"]
    assert gone.age.tolist() == [2]
    new = t.add(np.array([[9, 9]], np.float32))
    assert new.tolist() == [3]  # id 1 is not reused
    assert t.ids.tolist() == [0, 2, 3]
    assert t.is_new.tolist() == [False, False, True]


def test_history_is_bounded_and_ordered():
    t = TrackTable(max_history=3)
    t.add(np.array([[0, 0]], np.float32))
    for k in range(1, 6):
        t.move(np.array([[k, 0]], np.float32))
    assert t.history.shape == (1, 3, 2)
    (tail,) = t.tails()
    assert tail[:, 0].tolist() == [3, 4, 5]
    assert t.age.tolist() == [6]
    # A young track has a short tail.
    t.add(np.array([[7, 7]], np.float32))
    assert len(t.tails()[1]) == 1


def test_end_reports_rejected_prediction_when_finite():
    t = TrackTable()
    t.add(np.array([[10, 10], [20, 20]], np.float32))
    pred = np.array([[11, 12], [np.nan, np.nan]], np.float32)
    gone = t.end(np.array([True, True]), np.array(["outlier", "invalid"]), pixels=pred)
    np.testing.assert_allclose(gone.pixels, [[11, 12], [20, 20]])
    assert gone.reason.tolist() == ["outlier", "invalid"]
    assert len(t) == 0
    both = EndedTracks.concat([gone, EndedTracks.empty(), gone])
    assert len(both) == 4 and both.count("outlier") == 2


def test_table_rejects_wrong_lengths():
    t = TrackTable()
    t.add(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="2 live tracks"):
        t.move(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match="mask"):
        t.end(np.zeros(1, bool), "reset")


def test_detection_mask_blocks_discs_and_border():
    m = detection_mask((60, 80), np.array([[40, 30]], np.float32), min_distance=5, border=3)
    assert m[30, 40] == 0 and m[30, 44] == 0 and m[30, 47] == 255
    assert m[0, 40] == 0 and m[59, 40] == 0 and m[30, 2] == 0 and m[30, 3] == 255


def test_spread_select_fills_empty_cells_first():
    # 2x1 grid, quota 2 per cell; the left cell already has 2 tracks.
    existing = np.array([[5, 5], [10, 5]], np.float32)
    cand = np.array([[6, 8], [7, 9], [30, 5], [31, 6], [32, 7]], np.float32)  # strongest first
    idx = spread_select(cand, existing, want=2, shape=(20, 40), grid=(2, 1), target=4)
    assert idx.tolist() == [2, 3]
    # With more wanted than the quotas allow, the strongest leftovers fill up.
    idx = spread_select(cand, existing, want=4, shape=(20, 40), grid=(2, 1), target=4)
    assert idx.tolist() == [0, 1, 2, 3]


def test_redetect_fills_an_emptied_region_and_respects_min_distance():
    img = _texture()
    klt = KLTTracker()
    feats = klt.prepare(img)
    cfg = RedetectConfig(target_tracks=120, min_distance=8.0, border=4, grid=(4, 3))
    full = redetect(klt, feats, np.zeros((0, 2), np.float32), cfg)
    assert 60 <= len(full) <= 120
    # Keep only the tracks of the right half, as if the left half lost them.
    survivors = full.points[full.points[:, 0] >= 80]
    new = redetect(klt, feats, survivors, cfg)
    assert len(new) > 0
    assert len(survivors) + len(new) <= cfg.target_tracks
    assert np.count_nonzero(new.points[:, 0] < 80) >= 0.5 * len(new)  # mostly in the hole
    d = np.linalg.norm(new.points[:, None] - survivors[None], axis=2)
    assert d.min() >= cfg.min_distance - 0.5
    dn = np.linalg.norm(new.points[:, None] - new.points[None], axis=2)
    dn[np.diag_indices(len(new))] = np.inf
    assert dn.min() >= cfg.min_distance - 0.5
    b = cfg.border
    assert (new.points >= b - 0.5).all() and (new.points[:, 0] <= 160 - b).all()


def test_redetect_skips_when_enough_tracks_and_on_blank_image():
    klt = KLTTracker()
    cfg = RedetectConfig(target_tracks=10, redetect_below=0.9)
    feats = klt.prepare(_texture())
    pts = np.random.default_rng(1).uniform(10, 100, (9, 2)).astype(np.float32)
    assert len(redetect(klt, feats, pts, cfg)) == 0  # 9 >= 0.9 * 10
    blank = klt.prepare(np.zeros((120, 160), np.uint8))
    assert len(redetect(klt, blank, np.zeros((0, 2), np.float32), cfg)) == 0
