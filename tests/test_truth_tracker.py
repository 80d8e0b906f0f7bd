"""TruthTracker: ground-truth tracks of a rendered sequence, exact or with known noise."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.metrics import ate_rmse, path_length
from geometry.trajectory import Trajectory
from synthetic import SyntheticConfig, render_sequence
from synthetic.tracks import SequenceGroundTruth
from tracker.base import TrackStatus
from tracker.errors import TrackerInputError
from tracker.truth import TruthTracker
from vo_front.config import VOConfig
from vo_front.frontend import Frontend
from vo_front.sequences import open_sequence


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    config = SyntheticConfig(frames=40, width=240, height=180, profile="handheld", seed=2)
    return render_sequence(tmp_path_factory.mktemp("truth") / "seq", config)


def _frames(path, n):
    seq = open_sequence(path)
    return [seq[i].image for i in range(n)]


def test_exact_tracks_are_the_ground_truth(rendered):
    tracker = TruthTracker(rendered)
    a, b, c = (tracker.prepare(img) for img in _frames(rendered, 3))
    points = tracker.detect(a, 200).points
    out = tracker.track(a, points, c)  # two frames on, as from an anchor
    truth, visible = SequenceGroundTruth(rendered).gt_tracks(points.astype(np.float64), 0, 2)
    tracked = out.status == TrackStatus.TRACKED
    assert tracked.sum() > 100 and np.array_equal(tracked & ~visible, np.zeros_like(tracked))
    assert np.allclose(out.points[tracked], truth[tracked], atol=1e-3)


@pytest.mark.parametrize("drift", [False, True])
def test_noise_is_white_or_a_random_walk(rendered, drift):
    noise, n = 0.5, 10
    tracker = TruthTracker(rendered, noise_px=noise, drift=drift, seed=1)
    feats = [tracker.prepare(img) for img in _frames(rendered, n + 1)]
    start = tracker.detect(feats[0], 300).points
    points, alive = start, np.ones(len(start), bool)
    for k in range(n):  # frame to frame, feeding back what it returned
        out = tracker.track(feats[k], points, feats[k + 1])
        alive &= out.status == TrackStatus.TRACKED
        points = np.where(alive[:, None], out.points, points)
    truth, visible = SequenceGroundTruth(rendered).gt_tracks(start.astype(np.float64), 0, n)
    err = (points - truth)[alive & visible]
    assert len(err) > 100
    # white: the last frame's noise only; random walk: n steps of it
    expected = noise * (np.sqrt(n) if drift else 1.0)
    assert err.std() == pytest.approx(expected, rel=0.2)


def test_odometry_on_exact_tracks_is_exact(rendered):
    seq = open_sequence(rendered)
    config = VOConfig().override(["tracker.name=klt", "frontend.anchored=false"])
    frontend = Frontend(seq.camera, config, tracker=TruthTracker(rendered))
    stamps = [frontend.process(seq[i].image, seq[i].timestamp).timestamp for i in range(len(seq))]
    assert len(stamps) == len(seq)
    gt = Trajectory(np.asarray(stamps), np.stack([seq[i].gt_pose for i in range(len(seq))]))
    assert ate_rmse(frontend.trajectory(), gt) < 1e-3 * path_length(gt)


def test_frames_past_the_sequence_are_a_clear_error(rendered):
    tracker = TruthTracker(rendered)
    images = _frames(rendered, 1) * (len(SequenceGroundTruth(rendered)) + 1)
    with pytest.raises(TrackerInputError, match="past the 40 frames"):
        for img in images:
            tracker.prepare(img)
    with pytest.raises(ValueError, match="noise_px"):
        TruthTracker(rendered, noise_px=-1.0)


@pytest.mark.parametrize("correct", ["all", "wrong", "small"])
def test_corrected_tracker_replaces_the_positions_it_is_told_to(rendered, correct):
    """KLT's tracks with an error planted on half of them: "all" gives the truth
    everywhere, "wrong" only where the error is above wrong_px, "small" only below."""
    from tracker import create_tracker
    from tracker.base import TrackOutput
    from tracker.truth import CorrectedTracker

    klt = create_tracker("klt")
    plant = klt.track

    def off_by_5px_on_every_other(prev, points, cur, predicted=None, guesses=None):
        out = plant(prev, points, cur, predicted=predicted)
        moved = out.points.copy()
        moved[::2, 0] += 5.0
        return TrackOutput(moved, out.status, out.confidence)

    klt.track = off_by_5px_on_every_other
    tracker = CorrectedTracker(klt, rendered, correct, wrong_px=2.0)
    a, _, c = (tracker.prepare(img) for img in _frames(rendered, 3))
    points = tracker.detect(a, 200).points
    out = tracker.track(a, points, c)
    truth, visible = SequenceGroundTruth(rendered).gt_tracks(points.astype(np.float64), 0, 2)
    use = visible & (out.status == TrackStatus.TRACKED)
    error = np.linalg.norm(out.points - truth, axis=1)[use]
    planted = (np.arange(len(points)) % 2 == 0)[use]
    assert use.sum() > 100 and tracker.tracked == use.sum()
    exact = error < 1e-3
    if correct == "all":
        assert exact.all()
    elif correct == "wrong":  # the planted 5 px errors are gone, KLT's own small ones stay
        assert exact[planted].all() and not exact[~planted].all()
        assert error[~planted].max() < 2.0
    else:  # KLT's own small errors are gone, the planted ones stay
        assert exact[~planted].all() and (np.abs(error[planted] - 5.0) < 2.0).all()
    with pytest.raises(ValueError, match="correct must be one of"):
        CorrectedTracker(klt, rendered, "some")
