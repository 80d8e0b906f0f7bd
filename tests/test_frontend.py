"""Frontend mechanics (KLT tracker, tiny images): ids, ages, re-detection, bad frames."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import pytest

from geometry.camera import PinholeCamera
from tracker.base import TrackStatus
from tracker.klt import KLTTracker
from vo_front.config import FrontendConfig, TrackerConfig, VOConfig
from vo_front.errors import VoFrontError
from vo_front.frontend import Frontend
from vo_front.redetect import RedetectConfig


@dataclass
class _Result:
    pose: np.ndarray
    inliers: np.ndarray
    is_keyframe: bool = False
    state: str = "tracking"
    landmark_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    landmarks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    num_inliers: int = 0
    message: str = ""
    timings_ms: dict = field(default_factory=dict)


class RecordingOdometry:
    """Test double: records what the front-end hands over, flags chosen ids as outliers."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.outlier_ids: set[int] = set()

    def update(self, timestamp, track_ids, pixels, normalized):
        self.calls.append((timestamp, track_ids, pixels, normalized))
        inl = np.array([i not in self.outlier_ids for i in track_ids.tolist()], bool)
        return _Result(
            pose=np.eye(4),
            inliers=inl,
            num_inliers=int(inl.sum()),
            state="tracking" if len(track_ids) else "lost",
            timings_ms={"geometry": 0.5},
        )


def _world(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (60, 80)).astype(np.uint8)
    img = cv2.resize(img, (320, 240), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (3, 3), 0)


CAM = PinholeCamera(160, 120, 100.0, 100.0, 79.5, 59.5)


def _config(tracker: str = "transformer", **frontend) -> VOConfig:
    """A run's settings with these front-end fields and tracker."""
    return VOConfig(frontend=FrontendConfig(**frontend), tracker=TrackerConfig(name=tracker))


def _frontend(target: int = 150) -> tuple[Frontend, RecordingOdometry]:
    odo = RecordingOdometry()
    cfg = _config(tracker="klt", redetect=RedetectConfig(target_tracks=target))
    return Frontend(CAM, cfg, tracker=KLTTracker(), odometry=odo), odo


def test_track_ids_persist_with_ages_and_velocity():
    world = _world()
    fe, odo = _frontend()
    frames = [world[40:160, 20 + 2 * k : 180 + 2 * k].copy() for k in range(6)]
    results = [fe.process(img, 0.1 * k) for k, img in enumerate(frames)]
    first = results[0]
    assert len(first.tracks) > 50 and (first.tracks.status == "new").all()
    assert (first.tracks.age == 1).all()
    last = results[-1]
    kept = np.isin(first.tracks.ids, last.tracks.ids)
    assert kept.mean() > 0.8  # most tracks survive a 2 px/frame pan
    old = last.tracks.age == 6
    assert old.sum() >= 0.8 * len(first.tracks)
    assert np.isin(last.tracks.ids[old], first.tracks.ids).all()
    # Image moves left by 2 px per frame: tracked points too, to within LK accuracy.
    tracked = last.tracks.status == "tracked"
    np.testing.assert_allclose(np.median(last.tracks.velocity[tracked], axis=0), [-2, 0], atol=0.1)
    # Position of a persistent id moved by 10 px over 5 frames.
    i0 = {int(i): p for i, p in zip(first.tracks.ids, first.tracks.pixels, strict=True)}
    d = np.array(
        [p - i0[int(i)] for i, p in zip(last.tracks.ids[old], last.tracks.pixels[old], strict=True)]
    )
    np.testing.assert_allclose(np.median(d, axis=0), [-10, 0], atol=0.3)
    # Odometry got ids, pixels and the normalised coordinates of all live tracks.
    ts, ids, px, nrm = odo.calls[-1]
    assert ts == pytest.approx(0.5)
    np.testing.assert_array_equal(np.sort(ids), np.sort(last.tracks.ids))
    np.testing.assert_allclose(nrm, (px - [79.5, 59.5]) / 100.0, atol=1e-6)
    np.testing.assert_allclose(
        last.tracks.normalized, (last.tracks.pixels - [79.5, 59.5]) / 100.0, atol=1e-6
    )
    conf = last.tracks.confidence
    assert (conf[~tracked] == 1).all() and ((conf[tracked] > 0) & (conf[tracked] <= 1)).all()
    assert conf[tracked].mean() < 1  # KLT's forward-backward confidence, not a constant
    for key in ("prepare", "track", "redetect", "odometry", "geometry", "total"):
        assert key in last.timings_ms


def test_redetection_fills_region_whose_tracks_were_lost():
    world = _world(1)
    fe, odo = _frontend(target=200)
    r0 = fe.process(world[40:160, 40:200].copy(), 0.0)
    left = r0.tracks.pixels[:, 0] < 60
    assert left.sum() > 10
    # Flag every left-region track as a geometric outlier in the next frame.
    odo.outlier_ids = set(r0.tracks.ids[left].tolist())
    r1 = fe.process(world[40:160, 40:200].copy(), 0.1)
    assert set(r1.ended.ids[r1.ended.reason == "outlier"].tolist()) == odo.outlier_ids
    assert not np.isin(list(odo.outlier_ids), r1.tracks.ids).any()
    odo.outlier_ids = set()
    r2 = fe.process(world[40:160, 40:200].copy(), 0.2)
    new = r2.tracks.status == "new"
    assert np.count_nonzero(new & (r2.tracks.pixels[:, 0] < 60)) >= 0.5 * left.sum()
    # New points keep the min distance from surviving tracks.
    old_pts = r2.tracks.pixels[~new]
    d = np.linalg.norm(r2.tracks.pixels[new][:, None] - old_pts[None], axis=2)
    assert d.min() >= fe.config.frontend.redetect.min_distance - 0.5
    assert len(r2.tracks) <= 200


def test_bad_frames_do_not_stop_the_frontend():
    world = _world(2)
    fe, _ = _frontend()
    r = fe.process(world[40:160, 40:200].copy(), 0.0)
    n0 = len(r.tracks)
    black = fe.process(np.zeros((120, 160), np.uint8), 0.1)
    assert len(black.tracks) == 0 and len(black.ended) == n0
    assert "no texture" in black.message
    wrong = fe.process(np.zeros((100, 160), np.uint8), 0.2)
    assert wrong.skipped and wrong.pose is None and "size 160x100" in wrong.message
    again = fe.process(world[40:160, 40:200].copy(), 0.3)
    assert len(again.tracks) > 50 and (again.tracks.status == "new").all()
    assert again.tracks.ids.min() >= n0  # fresh ids, never reused
    colour = fe.process(cv2.cvtColor(world[40:160, 40:200], cv2.COLOR_GRAY2BGR), 0.4)
    assert (colour.tracks.status == "tracked").sum() > 0.8 * len(again.tracks)
    with pytest.raises(VoFrontError, match="uint8"):
        fe.process(np.zeros((120, 160), np.float32), 0.5)
    skipped = fe.skip(0.6, "frame 6: unreadable; skipped")
    assert skipped.skipped and skipped.index == 6
    back = fe.process(world[40:160, 40:200].copy(), 0.4)  # not after 0.4: skipped
    assert back.skipped and "not after" in back.message
    assert fe.process(world[40:160, 40:200].copy(), float("nan")).skipped
    assert fe.frame_index == 9
    ok = fe.process(world[40:160, 40:200].copy(), 0.7)
    assert not ok.skipped and (ok.tracks.status == "tracked").any()


def test_history_is_bounded():
    world = _world(3)
    odo = RecordingOdometry()
    cfg = _config(tracker="klt", max_history=4, redetect=RedetectConfig(target_tracks=50))
    fe = Frontend(CAM, cfg, tracker=KLTTracker(), odometry=odo)
    for k in range(8):
        r = fe.process(world[40:160, 40 + k : 200 + k].copy(), 0.1 * k)
    assert fe.table.history.shape[1] == 4
    assert max(len(t) for t in r.tails) == 4
    assert r.tracks.age.max() == 8


# --------------------------------------------------------------------------- rendered data


@pytest.fixture(scope="module")
def forward_sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("forward") / "seq"
    cfg = SyntheticConfig(frames=40, width=320, height=240, profile="forward", seed=0)
    return render_sequence(out, cfg)


def test_pose_error_on_rendered_sequence(forward_sequence):
    from geometry.metrics import absolute_trajectory_error, relative_pose_error
    from vo_front.sequences import open_sequence

    seq = open_sequence(forward_sequence)
    cfg = _config(tracker="klt", redetect=RedetectConfig(target_tracks=300))
    fe = Frontend(seq.camera, cfg)
    results = [fe.process(f.image, f.timestamp) for f in seq]
    assert all(r.pose is not None for r in results)
    assert results[-1].state == "tracking"
    assert sum(r.is_keyframe for r in results) >= 3
    assert len(results[-1].landmarks) > 50
    traj, gt = fe.trajectory(), seq.ground_truth
    assert len(traj) == len(seq)
    ate = absolute_trajectory_error(traj, gt, align="sim3")
    path = float(np.sum(np.linalg.norm(np.diff(gt.positions, axis=0), axis=1)))
    assert ate.rmse < 0.03 * path  # measured 0.7 % of the 1.3 m path
    rpe = relative_pose_error(traj, gt, delta=1, align="sim3")
    assert rpe.rot_rmse_deg < 0.5  # measured 0.07 deg
    # Ids persist: most tracks of frame 20 are still alive 5 frames later with age + 5.
    a, b = results[20].tracks, results[25].tracks
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    assert len(common) > 0.5 * len(a)
    np.testing.assert_array_equal(b.age[ib], a.age[ia] + 5)


def test_learned_tracker_runs_through_the_same_path(forward_sequence):
    from vo_front.sequences import open_sequence

    seq = open_sequence(forward_sequence)
    cfg = _config(tracker="transformer", redetect=RedetectConfig(target_tracks=200))
    fe = Frontend(seq.camera, cfg)
    results = [fe.process(seq[i].image, seq[i].timestamp) for i in range(4)]
    assert fe.tracker.name != "klt"
    assert fe.tracker.config.fb_check is False  # LearnedConfig's default
    override = VOConfig().override(["tracker.transformer.fb_check=true"])
    assert Frontend(seq.camera, override).tracker.config.fb_check is True
    assert len(results[0].tracks) > 50 and (results[0].tracks.status == "new").all()
    for r in results[1:]:
        assert np.count_nonzero(r.tracks.status == "tracked") > 0.3 * len(results[0].tracks)
        assert r.pose is not None and r.timings_ms["prepare"] > 0
    persisted = np.isin(results[0].tracks.ids, results[-1].tracks.ids)
    assert persisted.any()


def test_sudden_cut_loses_tracks_then_recovers(forward_sequence, tmp_path):
    from synthetic import SyntheticConfig, render_sequence
    from vo_front.sequences import open_sequence

    a = open_sequence(forward_sequence)
    other = SyntheticConfig(frames=24, width=320, height=240, profile="forward", seed=5)
    b = open_sequence(render_sequence(tmp_path / "other", other))
    cfg = _config(tracker="klt", redetect=RedetectConfig(target_tracks=300))
    fe = Frontend(a.camera, cfg)
    for i in range(30):
        before = fe.process(a[i].image, i / 30)
    assert before.state in ("tracking", "rotation")
    cut = fe.process(b[0].image, 1.0)
    assert len(cut.ended) > 0.8 * len(before.tracks)  # the old tracks end at the cut
    assert cut.state in ("lost", "initializing") and cut.message
    after = [fe.process(b[i].image, 1.0 + i / 30) for i in range(1, 24)]
    assert all(r.pose is not None and np.isfinite(r.pose).all() for r in after)
    assert after[-1].state in ("tracking", "rotation")  # re-initialised on the new scene


class _CountingKLT(KLTTracker):
    """KLT that records, per track() call, which frame the points are tracked from."""

    name = "counting"  # not "klt": anchored tracking is on by default

    def __init__(self) -> None:
        super().__init__()
        self.frame = -1
        self.calls: list[tuple[int, int, int]] = []  # (source frame, target frame, points)

    def prepare(self, image):
        self.frame += 1
        feats = super().prepare(image)
        feats.frame = self.frame
        return feats

    def track(self, prev, points, cur, predicted=None, guesses=None):
        self.calls.append((prev.frame, cur.frame, len(points)))
        return super().track(prev, points, cur, predicted)


def test_anchored_tracking_tracks_from_the_anchor_frame():
    world = _world(4)
    klt = _CountingKLT()
    cfg = _config(anchor_max_age=3, redetect=RedetectConfig(target_tracks=150))
    fe = Frontend(CAM, cfg, tracker=klt, odometry=RecordingOdometry())
    assert fe.anchored
    frames = [world[40:160, 20 + 2 * k : 180 + 2 * k].copy() for k in range(7)]
    results = [fe.process(img, 0.1 * k) for k, img in enumerate(frames)]
    sources = {}
    for src, dst, _ in klt.calls:
        sources.setdefault(dst, set()).add(src)
    assert sources[1] == {0} and sources[2] <= {0, 1} and 0 in sources[2]
    assert 0 in sources[3]  # still the anchor (age 3 reached after frame 3)
    assert 3 in sources[4] and 0 not in sources[4]  # re-anchored at frame 3
    # Positions stay right although frames are skipped over: 2 px/frame to the left.
    last = results[-1].tracks
    old = last.age == 7
    assert old.sum() > 0.5 * len(results[0].tracks)
    r0 = results[0].tracks
    first = {int(i): p for i, p in zip(r0.ids, r0.pixels, strict=True)}
    d = np.array([p - first[int(i)] for i, p in zip(last.ids[old], last.pixels[old], strict=True)])
    np.testing.assert_allclose(np.median(d, axis=0), [-12, 0], atol=0.3)
    assert not Frontend(CAM, _config(), tracker=KLTTracker(), odometry=None).anchored


def test_anchored_tracking_is_one_tracker_call_per_frame_and_refills_on_anchors():
    world = _world(5)
    klt = _CountingKLT()
    cfg = _config(anchor_max_age=4, redetect=RedetectConfig(target_tracks=150))
    odo = RecordingOdometry()
    fe = Frontend(CAM, cfg, tracker=klt, odometry=odo)
    frames = [world[40:160, 20 + k : 180 + k].copy() for k in range(12)]
    results = [fe.process(frames[0], 0.0)]
    # a third of the tracks die at frame 1: frame 2 becomes an anchor before its age is due
    odo.outlier_ids = set(results[0].tracks.ids[: len(results[0].tracks) // 3].tolist())
    results += [fe.process(frames[k], 0.1 * k) for k in range(1, 12)]
    targets = [dst for _, dst, _ in klt.calls]
    assert targets == list(range(1, 12))  # one call per frame, no chained second call
    sources = [src for src, _, _ in klt.calls]
    born = [k for k, r in enumerate(results) if r.tracks.is_new.any()]
    assert 2 in born and 1 not in born  # refilled at the early anchor, not on frame 1
    assert set(born) <= {0} | set(sources)  # only on anchor frames (no border fallback here)
    assert sources[:3] == [0, 0, 2] and 6 in sources  # anchor age 4: frame 2, then frame 6
    # every live track is tracked from its position in the anchor frame
    assert np.isfinite(fe.table.anchor).all()


class _BlindTracker(KLTTracker):
    """A learned-tracker stand-in that calls every point occluded."""

    name = "blind"
    border_fallback = True

    def track(self, prev, points, cur, predicted=None, guesses=None):
        out = super().track(prev, points, cur, predicted)
        out.status[:] = TrackStatus.OCCLUDED
        return out


@pytest.mark.parametrize("band", [12.0, None])
def test_border_fallback_moves_edge_tracks_by_klt(band):
    world = _world(6)
    cfg = _config(border_band=band, redetect=RedetectConfig(target_tracks=200, border=2))
    fe = Frontend(CAM, cfg, tracker=_BlindTracker(), odometry=RecordingOdometry())
    frames = [world[40:160, 20 + 2 * k : 180 + 2 * k].copy() for k in range(3)]
    first, second = (fe.process(img, 0.1 * k) for k, img in enumerate(frames[:2]))
    p0 = dict(zip(first.tracks.ids.tolist(), first.tracks.pixels, strict=True))
    edge = np.array([min(x, y, CAM.width - 1 - x, CAM.height - 1 - y) for x, y in p0.values()])
    ended = dict(zip(second.ended.ids.tolist(), second.ended.reason, strict=True))
    if band is None:  # the tracker's verdict stands: every track ends
        assert second.tracks.is_new.all() and set(ended.values()) == {"occluded"}
        return
    # interior tracks end as the tracker says; edge tracks follow the 2 px pan to the left
    interior = [i for i, e in zip(p0, edge, strict=True) if e >= band + 2]
    assert interior and all(ended.get(i) == "occluded" for i in interior)
    assert np.count_nonzero(edge < band - 2) >= 10
    kept = dict(zip(second.tracks.ids.tolist(), second.tracks.pixels, strict=True))
    near = [i for i, e in zip(p0, edge, strict=True) if e < band - 2 and i in kept]
    assert len(near) >= 0.7 * np.count_nonzero(edge < band - 2)
    steps = np.array([kept[i] - p0[i] for i in near])
    np.testing.assert_allclose(np.median(steps, axis=0), [-2, 0], atol=0.1)


def test_entering_keeps_points_the_flow_carries_in_from_their_edge():
    from vo_front.redetect import entering

    shape = (120, 160)
    tracks = np.stack(np.meshgrid(np.arange(10, 160, 20), np.arange(10, 120, 20)), -1)
    tracks = tracks.reshape(-1, 2).astype(np.float32)
    left, right, top = [3.0, 60.0], [156.0, 60.0], [80.0, 2.0]
    points = np.array([left, right, top], np.float32)
    pan_left = np.tile([-2.0, 0.0], (len(tracks), 1))  # content enters at the right edge
    np.testing.assert_array_equal(entering(points, tracks, pan_left, shape, 16.0), [0, 1, 0])
    pan_down = np.tile([0.3, 3.0], (len(tracks), 1))  # enters at the top
    np.testing.assert_array_equal(entering(points, tracks, pan_down, shape, 16.0), [0, 0, 1])
    fast = np.tile([-20.0, 0.0], (len(tracks), 1))
    assert not entering(points, tracks, fast, shape, 16.0).any()  # too fast: none
    assert not entering(points, tracks[:5], pan_left[:5], shape, 16.0).any()  # too few tracks


class _StandInTracker(KLTTracker):
    """A learned-tracker stand-in: anchored, with the border fallback."""

    name = "stand-in"
    border_fallback = True


@pytest.mark.parametrize("band", [32.0, None])
def test_entry_births_start_tracks_where_content_comes_into_view(band):
    """Between anchors, new tracks start at the edge the pan brings new content in from, and
    KLT moves them until the next anchor (FrontendConfig.entry_band); without it new tracks
    start only on anchor frames."""
    world = _world(8)
    cfg = _config(entry_band=band, anchor_max_age=8, redetect=RedetectConfig(target_tracks=150))
    fe = Frontend(CAM, cfg, tracker=_StandInTracker(), odometry=RecordingOdometry())
    frames = [world[40:160, 20 + 2 * k : 180 + 2 * k].copy() for k in range(10)]
    results = [fe.process(img, 0.1 * k) for k, img in enumerate(frames)]
    births = {}  # id -> (frame, first position)
    for k, r in enumerate(results):
        for i, p in zip(
            r.tracks.ids[r.tracks.is_new], r.tracks.pixels[r.tracks.is_new], strict=True
        ):
            births[int(i)] = (k, p)
    between = {i: b for i, b in births.items() if 0 < b[0] < 7}
    if band is None:
        assert not between  # the first anchor after frame 0 is frame 7
        return
    assert len({k for k, _ in between.values()}) >= 3
    starts = np.array([p for _, p in between.values()])
    assert (starts[:, 0] > CAM.width - 1 - band).all()  # at the right edge, where the pan enters
    last = results[6].tracks
    steps = [
        (p - between[int(i)][1]) / (6 - between[int(i)][0])
        for i, p in zip(last.ids, last.pixels, strict=True)
        if int(i) in between and between[int(i)][0] < 6
    ]
    assert len(steps) >= 0.8 * sum(k < 6 for k, _ in between.values())
    np.testing.assert_allclose(np.median(steps, axis=0), [-2.0, 0.0], atol=0.1)  # KLT moved them
    # the anchor at frame 7 gave every track born until then an anchor position
    before = np.array([births[int(i)][0] <= 7 for i in fe.table.ids])
    assert np.isfinite(fe.table.anchor[before]).all()


class _GuessRecordingKLT(KLTTracker):
    """KLT, anchored, recording the guesses the front-end hands over."""

    name = "guess-recording"

    def __init__(self) -> None:
        super().__init__()
        self.guesses: list[np.ndarray | None] = []

    def track(self, prev, points, cur, predicted=None, guesses=None):
        self.guesses.append(None if guesses is None else guesses.copy())
        return super().track(prev, points, cur, predicted)


def test_anchored_tracking_guesses_each_tracks_constant_velocity_position():
    """The tracker gets each track's last position + last step as a second candidate (the
    learned tracker polishes from it too), NaN for a track without a step yet."""
    world = _world(9)
    klt = _GuessRecordingKLT()
    fe = Frontend(CAM, _config(anchor_max_age=8), tracker=klt, odometry=RecordingOdometry())
    frames = [world[40:160, 40 + 2 * k : 200 + 2 * k].copy() for k in range(4)]
    results = [fe.process(img, 0.1 * k) for k, img in enumerate(frames)]
    assert fe.anchored and len(klt.guesses) == 3
    assert np.isnan(klt.guesses[0]).all()  # frame 1: no track has a step yet
    before = results[1].tracks  # the table the frame-2 guesses were made from
    old = before.age >= 2
    assert old.sum() > 50
    expected = before.pixels[old] + before.velocity[old]
    np.testing.assert_allclose(klt.guesses[1][old], expected, atol=1e-4)
    np.testing.assert_allclose(np.median(before.velocity[old], axis=0), [-2, 0], atol=0.2)
    assert np.isnan(klt.guesses[1][~old]).all()
    chained = Frontend(CAM, _config(anchored=False), tracker=_GuessRecordingKLT(), odometry=None)
    for k, img in enumerate(frames):
        chained.process(img, 0.1 * k)
    assert not chained.anchored and chained.tracker.guesses == [None] * 3


def test_a_config_of_the_wrong_type_is_a_clear_error():
    with pytest.raises(VoFrontError, match=r"VOConfig\(frontend=\.\.\.\)"):
        Frontend(CAM, FrontendConfig(), tracker=KLTTracker(), odometry=RecordingOdometry())
