"""The visual-odometry front-end: frames in, tracks with persistent ids and poses out.

One call of `Frontend.process` per frame::

    image -> tracker.prepare          (backbone / pyramid, once; kept as next "previous")
          -> tracker.track            (live tracks from the anchor or the previous frame;
                                       opt-in: searched near constant-velocity guesses)
          -> border fallback          (learned tracker: tracks near the image edge by KLT)
          -> end rejected tracks      (occluded / low confidence / fb failed / left image)
          -> end flow outliers        (opt-in: a step unlike its neighbours', a wrong match)
          -> re-detection             (tracker.detect where tracks were lost; anchored:
                                       on the frame that becomes the next anchor, and
                                       between anchors where content enters at the edge)
          -> undistort -> Odometry.update (essential matrix RANSAC, triangulation, smoother)
          -> outlier rescue           (opt-in, learned tracker: rejected tracks moved by KLT
                                       instead, kept where that agrees with the pose)
          -> end geometric outliers
          -> FrameResult

Anchored tracking (the default for the learned tracker, off for KLT): tracks are moved
from an *anchor* frame straight into the current frame, not chained frame to frame, so
the tracker's per-step error does not accumulate. The tracks have positions in the anchor
frame, so one tracker call per frame moves them all: new tracks are detected on the frame
that becomes the next anchor (every ``anchor_max_age`` frames, or sooner when fewer than
``anchor_min_share`` of the anchor's tracks are left). Until then the tracks that end are
not replaced, except at the image edge where the flow brings new content into view:
tracks born there (``entry_band``) are moved by KLT until the next anchor, so that they
start when their region appears, as KLT's do. The earlier policy (new tracks everywhere on
every frame, chained from the previous frame until the next anchor) needed a second
tracker call per frame (1.88 calls, 192 vs 130 ms CPU per frame at 640x480, interleaved
A/B) and its tracks were less accurate against exact ground truth (rendered handheld, seed
1: 4.1 % vs 3.5 % of the tracks > 2 px off; mean track length 39.2 vs 41.6 frames). KLT
is better chained.

New tracks are detected before the odometry step so that their first observation
(this frame) reaches the odometry; the regions freed by this frame's outliers are
refilled at the next re-detection.

Bad frames do not stop the front-end: a frame of the wrong size or with a timestamp not
after the previous frame's is skipped (the result has ``skipped=True``, no pose and a
message; tracks survive to the next frame); a black or
textureless frame ends every track, the odometry sees no points and says so in its
state, and tracking restarts from fresh detections when texture returns.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from geometry.camera import Camera
from tracker.base import Tracker, TrackStatus, edge_distance
from tracker.refine import affine_match_score, refine_positions
from vo_front.errors import VoFrontError
from vo_front.redetect import RedetectConfig, entering, redetect
from vo_front.tracks import EndedTracks, EndReason, TrackTable

__all__ = ["FrameResult", "Frontend", "FrontendConfig", "Tracks"]

# Tracker settings the front-end chooses (FrontendConfig.tracker_options override them).
# The learned tracker's forward-backward check (a second coarse pass) is off here: the
# geometry already rejects the tracks it would catch. Measured on rendered sequences (seed
# 1, not the benchmark's): +39 ms CPU per frame at 640x480, surviving tracks no more
# accurate (illumination: 7.7 % > 2 px either way), ATE 0.0182 vs 0.0166 (illumination),
# and 1 lost frame on the fast sequence (none without it).
TRACKER_DEFAULTS: dict[str, dict[str, Any]] = {"transformer": {"fb_check": False}}


def tracker_options(name: str, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """`create_tracker` keywords of the front-end's tracker ``name``: TRACKER_DEFAULTS under
    ``options`` (a ready ``config`` dataclass in ``options`` is taken as it is)."""
    options = dict(options or {})
    if "config" in options:
        return options
    return {**TRACKER_DEFAULTS.get(name, {}), **options}


# a rescued position must be this far from the rejected one (else it is the same point)
RESCUE_MIN_SHIFT_PX = 1.0
# a candidate of another start must be this far from the tracker's position (and its start)
OTHER_START_MIN_PX = 1.0
NEIGHBOUR_START_K = 8  # the neighbours whose median flow makes a track's neighbour start

_STATUS_REASON = {
    int(TrackStatus.OCCLUDED): EndReason.OCCLUDED,
    int(TrackStatus.LOW_CONFIDENCE): EndReason.LOW_CONFIDENCE,
    int(TrackStatus.FB_FAILED): EndReason.FB_FAILED,
    int(TrackStatus.INVALID): EndReason.INVALID,
}


@dataclass
class FrontendConfig:
    """Front-end settings; the defaults run the learned tracker with 512 tracks."""

    tracker: str = "transformer"  # "transformer" | "klt" (see tracker.registry)
    # passed to create_tracker, over the front-end's own defaults (TRACKER_DEFAULTS)
    tracker_options: dict[str, Any] = field(default_factory=dict)
    redetect: RedetectConfig = field(default_factory=RedetectConfig)
    odometry: Any = None  # vo_front.odometry.OdometryConfig; None = its defaults
    max_history: int = 32  # positions kept per track (for tails / velocity)
    # Anchored tracking: track from an anchor frame straight into the current one instead of
    # chaining frame to frame, so per-step errors do not accumulate. None = on for every
    # tracker but KLT. A new anchor, where new tracks are detected (and, between anchors,
    # only the entry births below), is taken every anchor_max_age frames, or when fewer
    # than anchor_min_share of the tracks with an anchor position are left.
    anchored: bool | None = None
    anchor_max_age: int = 20
    anchor_min_share: float = 0.8
    min_texture: float = 2.0  # grey-level std below which a frame counts as textureless
    # a track whose last step differs from the median step of its flow_neighbours nearest
    # tracks by more than flow_outlier_px ends (a jump to a wrong match, which the epipolar
    # test misses when it runs along the epipolar line); None = off. Off by default: at 3 px
    # it helped fast motion (rendered tuning seeds) but shortened every track and left the
    # benchmark's ATE mixed (docs/vo_experiments.md)
    flow_outlier_px: float | None = None
    flow_neighbours: int = 8
    # motion prior: each track is expected at its last position + its last step (a new
    # track: + the median step of the others); KLT starts its search there, the learned
    # tracker searches only within LearnedConfig.search_radius of it. Off by default: it
    # helped KLT on 7 of 11 rendered tuning sequences but hurt it on the benchmark's, and
    # hurt the learned tracker on 9 of 11 (docs/vo_experiments.md)
    motion_prior: bool = False
    # border fallback, for trackers with border_fallback = True (the learned one): a track
    # whose previous, constant-velocity or tracked position lies within border_band px of
    # the image edge is moved by KLT from the previous frame instead (forward-backward
    # checked). The learned tracker is weak there: on rendered handheld tuning seed 1, 57 %
    # of its tracks 0-4 px from the edge and 22 % at 4-8 px were > 2 px off (1.4 % in the
    # interior; benchmarks/track_quality.py). None = off
    border_band: float | None = 12.0
    # outlier rescue, with the border fallback: a tracked point the odometry rejects is
    # tracked again by KLT from the previous frame; where KLT's position differs from the
    # rejected one and agrees with the frame's pose (Odometry.check_tracks) the track lives
    # on at it and is moved by KLT until the next anchor. It wins back the slow-motion
    # track length the learned tracker's interior wrong matches cost (rendered handheld
    # tuning seed 1: 251 outlier ends -> 88, KLT 78) but costs ATE on fast motion (validation
    # fast median 0.31 -> 0.50 % of the path), so it is off (docs/vo_changes.md)
    outlier_rescue: bool = False
    # entry births, for anchored tracking with the border fallback: between anchors, new
    # tracks start within entry_band px of the image edge where their neighbours' flow
    # carries them into the image at less than entry_max_flow px a frame, and KLT moves them
    # from the previous frame until the next anchor. Without them new tracks start only on
    # anchor frames, up to anchor_max_age frames after their region came into view, which
    # cut the slow-motion tracks short (rendered handheld tuning seed 1: 41.0 frames, KLT's
    # 43.9; 45.8 with them; docs/vo_changes.md). Not in fast flow: there they cost ATE on
    # the fast tuning seeds (22 runs, geometric mean 1.36x; 0.96x with the limit). None = off
    entry_band: float | None = 32.0
    entry_max_flow: float = 16.0
    # velocity start, for anchored tracking with a photometric polish (the learned tracker):
    # the polish also starts from each track's constant-velocity position, and where it ends
    # more than a pixel from the tracker's position, the one whose affine-warped patch
    # correlates better with the anchor's wins (tracker.refine.affine_match_score). It mends
    # wrong matches a few px off, beyond the polish's reach: on rendered occlusion tuning
    # seed 2, 917 tracks ended as geometric outliers (86 % truly visible, 4.2 px off), 513
    # with it. Out of sample the tracks got longer and the ATE fell (geometric mean 0.76-0.89x
    # per group of rendered sequences), for ~6 % of the frame time (docs/vo_changes.md)
    velocity_start: bool = True
    # neighbour start, beside the velocity start: the polish also starts from where the
    # median flow of a track's 8 nearest tracks (from the anchor) puts it, and the best of
    # the three affine-warped matches wins. It reaches wrong matches of tracks too young for
    # a velocity. Off: on the 22 fast tuning runs it took the ATE to 0.67x and on the 6 slow
    # ones to 0.80x, but out of sample it moved the ATE only within the noise (fast 1.21x,
    # slow 0.96x, real 0.97x), for +5-18 ms a frame; the tracks got longer (TUM 8.4 -> 8.7
    # frames, KLT 8.6) and KITTI's ATE fell by 8 % (docs/vo_experiments.md)
    neighbour_start: bool = False


@dataclass
class Tracks:
    """The live tracks after one frame, row i describing one track (VINS-Mono's fields)."""

    ids: np.ndarray  # (N,) int64, persistent
    pixels: np.ndarray  # (N, 2) float32 u, v
    normalized: np.ndarray  # (N, 2) float64 undistorted x/z, y/z
    velocity: np.ndarray  # (N, 2) float32 pixel velocity (px / frame), 0 for new tracks
    age: np.ndarray  # (N,) int32 frames observed, 1 for a track born in this frame
    status: np.ndarray  # (N,) str "new" | "tracked"
    confidence: np.ndarray  # (N,) float32 tracker confidence of the last step, 1 for new

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def is_new(self) -> np.ndarray:
        return self.status == "new"


@dataclass
class FrameResult:
    """Everything the front-end knows after one frame."""

    index: int
    timestamp: float
    tracks: Tracks
    ended: EndedTracks  # tracks that ended in this frame, with their reasons
    pose: np.ndarray | None  # (4, 4) world_T_camera; None only for a skipped frame
    is_keyframe: bool
    landmark_ids: np.ndarray  # (M,) int64
    landmarks: np.ndarray  # (M, 3) float64 world points
    state: str  # the odometry's state, or "skipped"
    message: str  # what happened, human-readable ("" when nothing special)
    timings_ms: dict[str, float]
    num_inliers: int = 0
    skipped: bool = False
    image: np.ndarray | None = field(default=None, repr=False)  # the grey frame processed
    tails: list[np.ndarray] = field(default_factory=list, repr=False)  # recent px per track

    @property
    def inlier_ratio(self) -> float:
        """Share of the tracked (not new) points the odometry kept; 0 when none was tracked."""
        kept = int(np.count_nonzero(~self.tracks.is_new))
        n = kept + self.ended.count(EndReason.OUTLIER)
        return kept / n if n else 0.0


def _to_grey(image: np.ndarray, index: int) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise VoFrontError(
            f"frame {index}: expected a numpy image, got {type(image).__name__}; "
            "pass a uint8 (H, W) grey or (H, W, 3) BGR array"
        )
    if image.dtype != np.uint8:
        raise VoFrontError(
            f"frame {index}: expected dtype uint8, got {image.dtype}; "
            "scale to 0..255 and cast with .astype(np.uint8)"
        )
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)
    if image.ndim != 2:
        raise VoFrontError(
            f"frame {index}: expected a (H, W) grey or (H, W, 3) BGR image, got shape {image.shape}"
        )
    return np.ascontiguousarray(image)


class Frontend:
    """Monocular VO front-end. Feed frames in order with `process`."""

    def __init__(
        self,
        camera: Camera,
        config: FrontendConfig | None = None,
        *,
        tracker: Tracker | None = None,
        odometry: Any = None,
    ) -> None:
        """``tracker`` / ``odometry`` override the ones built from ``config`` (e.g. to share
        loaded weights between runs)."""
        self.camera = camera
        self.config = config or FrontendConfig()
        if tracker is None:
            from tracker.registry import create_tracker

            options = tracker_options(self.config.tracker, self.config.tracker_options)
            tracker = create_tracker(self.config.tracker, **options)
        self.tracker = tracker
        if odometry is None:
            from vo_front.odometry import Odometry, OdometryConfig

            odometry = Odometry(camera, self.config.odometry or OdometryConfig())
        self.odometry = odometry
        self.table = TrackTable(self.config.max_history)
        anchored = self.config.anchored
        self.anchored = (getattr(tracker, "name", "") != "klt") if anchored is None else anchored
        self._anchor = None  # anchor frame's features (anchored tracking)
        self._anchor_age = 0
        self._anchor_tracks = 0  # live tracks when the anchor was taken
        self._prev = None  # previous frame's features
        self._border_klt = None
        if self.config.border_band is not None and getattr(tracker, "border_fallback", False):
            from tracker.klt import KLTTracker

            self._border_klt = KLTTracker()
        self._klt_ids = np.zeros(0, np.int64)  # KLT moves these until the next anchor
        self._index = 0
        self._last_timestamp: float | None = None

    @property
    def border_fallback(self) -> bool:
        """Whether tracks near the image edge are moved by KLT (FrontendConfig.border_band)."""
        return self._border_klt is not None

    @property
    def entry_births(self) -> bool:
        """Whether new tracks start between anchors where content enters (entry_band)."""
        return self.anchored and self._border_klt is not None and self.config.entry_band is not None

    @property
    def velocity_start(self) -> bool:
        """Whether anchored tracks also get the polish from their constant-velocity position
        (FrontendConfig.velocity_start; trackers with a photometric polish only)."""
        return self._polished_anchored and self.config.velocity_start

    @property
    def neighbour_start(self) -> bool:
        """Whether anchored tracks also get the polish from their neighbours' flow
        (FrontendConfig.neighbour_start; trackers with a photometric polish only)."""
        return self._polished_anchored and self.config.neighbour_start

    @property
    def other_starts(self) -> bool:
        """Whether the polish also runs from any start besides the tracker's position."""
        return self.velocity_start or self.neighbour_start

    @property
    def _polished_anchored(self) -> bool:
        config = getattr(self.tracker, "config", None)
        polished = getattr(config, "photometric_refine", False) and hasattr(config, "refine")
        return self.anchored and polished

    @property
    def frame_index(self) -> int:
        """Index the next processed frame will get."""
        return self._index

    def trajectory(self):
        """The odometry's trajectory so far (geometry.trajectory.Trajectory)."""
        return self.odometry.trajectory()

    def skip(self, timestamp: float, message: str) -> FrameResult:
        """Record a frame that could not be read (no pose; live tracks carry over)."""
        index = self._index
        self._index += 1
        return self._skipped(index, timestamp, message, time.perf_counter())

    # ------------------------------------------------------------------ one frame
    def process(self, image: np.ndarray, timestamp: float) -> FrameResult:
        """Track, re-detect and estimate the pose for one frame (grey or BGR uint8)."""
        t_start = time.perf_counter()
        index = self._index
        self._index += 1
        timings: dict[str, float] = {}
        grey = _to_grey(image, index)
        try:
            timestamp = float(timestamp)
        except (TypeError, ValueError):
            raise VoFrontError(
                f"frame {index}: timestamp {timestamp!r} is not a number; pass seconds as float"
            ) from None
        if not np.isfinite(timestamp) or (
            self._last_timestamp is not None and timestamp <= self._last_timestamp
        ):
            return self._skipped(
                index,
                float(timestamp),
                f"frame {index}: timestamp {timestamp!r} is not after the previous frame's "
                f"({self._last_timestamp!r}); frame skipped",
                t_start,
            )
        expected = (self.camera.height, self.camera.width)
        if grey.shape != expected:
            return self._skipped(
                index,
                timestamp,
                f"frame {index}: size {grey.shape[1]}x{grey.shape[0]} differs from the "
                f"camera's {expected[1]}x{expected[0]}; frame skipped",
                t_start,
            )

        t = time.perf_counter()
        feats = self.tracker.prepare(grey)
        timings["prepare"] = _ms(t)

        notes: list[str] = []
        ended: list[EndedTracks] = []
        textureless = float(grey.std()) < self.config.min_texture
        t = time.perf_counter()
        if textureless:
            notes.append(f"frame {index} has no texture (grey std {grey.std():.2f}); tracks lost")
            ended.append(self.table.clear(EndReason.RESET))
            self._anchor = None
        elif self._prev is not None and len(self.table):
            pts, status, conf = self._track(feats)
            ended.append(self._end_rejected(pts, status, conf))
            if self.config.flow_outlier_px is not None:
                jumped = flow_outliers(
                    self.table.points - self.table.velocity,
                    self.table.velocity,
                    self.config.flow_neighbours,
                    self.config.flow_outlier_px,
                )
                ended.append(self.table.end(jumped, EndReason.FLOW_OUTLIER))
        timings["track"] = _ms(t)

        t = time.perf_counter()
        new_anchor = self.anchored and self._new_anchor_due()
        if not textureless and (new_anchor or not self.anchored):
            found = redetect(self.tracker, feats, self.table.points, self.config.redetect)
            if len(found):
                self.table.add(found.points)
        elif not textureless and self.entry_births:
            self._entry_births(feats)
        timings["redetect"] = _ms(t)

        t = time.perf_counter()
        normalized = self.camera.undistort_points(self.table.points.astype(np.float64))
        bad = ~np.isfinite(normalized).all(axis=1)
        if bad.any():
            ended.append(self.table.end(bad, EndReason.INVALID))
            normalized = normalized[~bad]
        timings["undistort"] = _ms(t)

        t = time.perf_counter()
        odo = self.odometry.update(
            float(timestamp), self.table.ids.copy(), self.table.points.copy(), normalized
        )
        timings["odometry"] = _ms(t)
        for key, value in (getattr(odo, "timings_ms", None) or {}).items():
            if key != "total":  # the odometry's own total is "odometry" here
                timings[key] = float(value)

        inliers = np.asarray(odo.inliers, bool).reshape(-1)
        if len(inliers) != len(self.table):
            raise VoFrontError(
                f"odometry returned {len(inliers)} inlier flags for {len(self.table)} tracks"
            )
        outlier = ~inliers & ~self.table.is_new
        if outlier.any() and self._border_klt is not None and self.config.outlier_rescue:
            t = time.perf_counter()
            rows, nrm = self._rescue(feats, np.flatnonzero(outlier))
            normalized[rows] = nrm
            outlier[rows] = False
            timings["rescue"] = _ms(t)
        if outlier.any():
            ended.append(self.table.end(outlier, EndReason.OUTLIER))
            normalized = normalized[~outlier]

        self._prev = feats
        self._last_timestamp = float(timestamp)
        if self.anchored:
            self._anchor_age += 1
            if new_anchor:  # this frame is the next anchor: every live track's start
                self._anchor, self._anchor_age = feats, 0
                self._anchor_tracks = len(self.table)
                self.table.set_anchor()
                self._klt_ids = self._klt_ids[:0]
        pose = np.asarray(odo.pose, np.float64) if odo.pose is not None else None
        if odo.message:
            notes.append(str(odo.message))
        timings["total"] = _ms(t_start)
        table = self.table
        return FrameResult(
            index=index,
            timestamp=float(timestamp),
            tracks=Tracks(
                ids=table.ids.copy(),
                pixels=table.points.copy(),
                normalized=np.asarray(normalized, np.float64),
                velocity=table.velocity.copy(),
                age=table.age.copy(),
                status=np.where(table.is_new, "new", "tracked"),
                confidence=table.confidence.copy(),
            ),
            ended=EndedTracks.concat(ended),
            pose=pose,
            is_keyframe=bool(odo.is_keyframe),
            landmark_ids=np.asarray(
                odo.landmark_ids if odo.landmark_ids is not None else [], np.int64
            ).reshape(-1),
            landmarks=np.asarray(
                odo.landmarks if odo.landmarks is not None else np.zeros((0, 3)), np.float64
            ).reshape(-1, 3),
            state=str(odo.state),
            message="; ".join(notes),
            timings_ms=timings,
            num_inliers=int(odo.num_inliers),
            image=grey,
            tails=table.tails(),
        )

    # ------------------------------------------------------------------ helpers
    def _track(self, feats) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, status and confidence of every live track in the current frame: one
        tracker call, from the anchor frame (anchored) or from the previous frame."""
        table = self.table
        kwargs = {"predicted": self._predicted()} if self.config.motion_prior else {}
        if self.anchored and self._anchor is not None:
            out = self.tracker.track(self._anchor, table.anchor, feats, **kwargs)
            if self.other_starts:
                out.points[:] = self._other_starts(feats, out.points, out.status)
        else:
            out = self.tracker.track(self._prev, table.points, feats, **kwargs)
        if self._border_klt is None or getattr(feats, "image", None) is None:
            return out.points, out.status, out.confidence
        return self._border_fallback(feats, out.points, out.status, out.confidence)

    def _other_starts(self, feats, points: np.ndarray, status: np.ndarray) -> np.ndarray:
        """``points``, each anchored track moved to where the polish from another start ends
        if that matches the anchor's patch better: the track's constant-velocity position
        (FrontendConfig.velocity_start) and its neighbours' flow (neighbour_start)."""
        table, refine = self.table, self.tracker.config.refine
        rows = np.flatnonzero(
            (status == int(TrackStatus.TRACKED)) & np.isfinite(table.anchor[:, 0])
        )
        if not len(rows):
            return points
        anchor, current = table.anchor[rows], points[rows]
        starts = []
        if self.config.velocity_start:
            velocity = (table.points[rows] + table.velocity[rows]).astype(np.float32)
            velocity[table.age[rows] < 2] = np.nan  # no velocity yet
            starts.append(velocity)
        if self.config.neighbour_start:
            starts.append(neighbour_flow(anchor, current))
        image1, image2 = self._anchor.image, feats.image
        patches = getattr(self._anchor, "patches", None)  # tracker.refine.PatchCache
        options = [current]  # (rows, 2) each: the tracker's position, then each start's
        for start in starts:
            polished = np.full_like(current, np.nan)
            idx = np.flatnonzero(np.linalg.norm(current - start, axis=1) > OTHER_START_MIN_PX)
            if len(idx):
                pos, ok = refine_positions(image1, anchor[idx], image2, start[idx], refine, patches)
                ok &= np.linalg.norm(pos - current[idx], axis=1) > OTHER_START_MIN_PX
                polished[idx[ok]] = pos[ok]
            options.append(polished)
        candidates = np.stack(options)  # (S, rows, 2), NaN where a start gave nothing
        scored = np.isfinite(candidates[..., 0])
        scored[0] = scored[1:].any(axis=0)
        if not scored[0].any():
            return points
        s, r = np.nonzero(scored)
        window, iterations = refine.affine_window or refine.window, refine.affine_iterations
        score = np.full(scored.shape, -np.inf)
        score[s, r] = affine_match_score(
            image1, anchor[r], image2, candidates[s, r], window, iterations, patches
        )
        best = score.argmax(axis=0)  # the first of equals: the tracker's position wins ties
        points = points.copy()
        points[rows] = candidates[best, np.arange(len(rows))]
        return points

    def _border_fallback(
        self, feats, points: np.ndarray, status: np.ndarray, confidence: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tracker's output with the tracks near the image edge (FrontendConfig.border_band)
        and the rescued ones (until the next anchor) moved by KLT from the previous frame
        instead, on the features' ``image`` (what the tracker saw: the learned tracker's may be
        denoised)."""
        table = self.table
        shape = (self.camera.height, self.camera.width)
        band = float(self.config.border_band)

        def near_edge(p: np.ndarray) -> np.ndarray:
            with np.errstate(invalid="ignore"):
                return edge_distance(p, shape) < band  # False for NaN

        points = np.asarray(points, np.float32).reshape(-1, 2)
        at_edge = near_edge(table.points) | near_edge(table.points + table.velocity)
        at_edge |= (status == int(TrackStatus.TRACKED)) & near_edge(points)
        at_edge |= np.isin(table.ids, self._klt_ids)
        if not at_edge.any():
            return points, status, confidence
        klt = self._border_klt.track(self._prev, table.points[at_edge], feats)
        points, status, confidence = points.copy(), status.copy(), confidence.copy()
        points[at_edge], status[at_edge], confidence[at_edge] = (
            klt.points,
            klt.status,
            klt.confidence,
        )
        return points, status, confidence

    def _rescue(self, feats, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows among ``rows`` (tracks the odometry rejected) that KLT moves from the previous
        frame to a new position the odometry accepts (FrontendConfig.outlier_rescue), with
        their normalised coordinates; the table takes those positions."""
        check = getattr(self.odometry, "check_tracks", None)
        none = np.zeros(0, np.int64), np.zeros((0, 2))
        if check is None or getattr(feats, "image", None) is None:
            return none
        table = self.table
        start = table.points[rows] - table.velocity[rows]
        klt = self._border_klt.track(self._prev, start, feats)
        moved = np.linalg.norm(klt.points - table.points[rows], axis=1) > RESCUE_MIN_SHIFT_PX
        h, w = self.camera.height, self.camera.width
        inside = (klt.points >= 0).all(axis=1) & (klt.points <= [w - 1, h - 1]).all(axis=1)
        cand = (klt.status == int(TrackStatus.TRACKED)) & moved & inside
        if not cand.any():
            return none
        nrm = self.camera.undistort_points(klt.points[cand].astype(np.float64))
        finite = np.isfinite(nrm).all(axis=1)
        ok = np.zeros(len(nrm), bool)
        ok[finite] = check(table.ids[rows[cand]][finite], nrm[finite])
        kept = rows[cand][ok]
        table.correct(kept, klt.points[cand][ok])
        self._klt_ids = np.union1d(self._klt_ids, table.ids[kept])
        return kept, nrm[ok]

    def _entry_births(self, feats) -> None:
        """New tracks where the flow brings new content in at the edge (FrontendConfig.
        entry_band); KLT moves them until the next anchor gives them an anchor position."""
        table, band = self.table, self.config.entry_band
        found = redetect(self.tracker, feats, table.points, self.config.redetect, edge_band=band)
        if not len(found):
            return
        moved = ~table.is_new & (table.age >= 2)
        shape = (self.camera.height, self.camera.width)
        keep = entering(
            found.points,
            table.points[moved],
            table.velocity[moved],
            shape,
            self.config.entry_max_flow,
        )
        if keep.any():
            self._klt_ids = np.union1d(self._klt_ids, table.add(found.points[keep]))

    def _predicted(self) -> np.ndarray:
        """Constant-velocity positions of the live tracks in the next frame; a new track
        (no step yet) moves by the median step of the others, NaN when there are none."""
        table = self.table
        step = table.velocity.copy()
        new = table.age < 2
        if new.any():
            step[new] = np.median(step[~new], axis=0) if (~new).any() else np.nan
        return (table.points + step).astype(np.float32)

    def _new_anchor_due(self) -> bool:
        """This frame becomes the anchor: none yet, the anchor is old, or too few tracks."""
        return (
            self._anchor is None
            or self._anchor_age + 1 >= self.config.anchor_max_age
            or np.isfinite(self.table.anchor[:, 0]).sum()
            < self.config.anchor_min_share * max(self._anchor_tracks, 1)
        )

    def _end_rejected(
        self, points: np.ndarray, status: np.ndarray, confidence: np.ndarray
    ) -> EndedTracks:
        """Move the tracks the tracker kept, end the rest with their reasons."""
        points = np.asarray(points, np.float32).reshape(-1, 2)
        status = np.asarray(status).astype(np.int64).reshape(-1)
        h, w = self.camera.height, self.camera.width
        finite = np.isfinite(points).all(axis=1)
        with np.errstate(invalid="ignore"):
            inside = (
                finite
                & (points[:, 0] >= -0.5)
                & (points[:, 0] <= w - 0.5)
                & (points[:, 1] >= -0.5)
                & (points[:, 1] <= h - 0.5)
            )
        reason = np.array([_STATUS_REASON.get(int(s), EndReason.INVALID) for s in status])
        reason = np.where(finite & ~inside, EndReason.LEFT_IMAGE, reason).astype("<U16")
        keep = (status == int(TrackStatus.TRACKED)) & inside
        gone = self.table.end(~keep, reason, pixels=points)
        self.table.move(points[keep], np.asarray(confidence, np.float32).reshape(-1)[keep])
        return gone

    def _skipped(self, index: int, timestamp: float, message: str, t_start: float) -> FrameResult:
        table = self.table
        empty = np.zeros(0, np.int64)
        return FrameResult(
            index=index,
            timestamp=float(timestamp),
            tracks=Tracks(
                ids=table.ids.copy(),
                pixels=table.points.copy(),
                normalized=self.camera.undistort_points(table.points.astype(np.float64)),
                velocity=np.zeros_like(table.velocity),
                age=table.age.copy(),
                status=np.where(table.is_new, "new", "tracked"),
                confidence=table.confidence.copy(),
            ),
            ended=EndedTracks.empty(),
            pose=None,
            is_keyframe=False,
            landmark_ids=empty,
            landmarks=np.zeros((0, 3)),
            state="skipped",
            message=message,
            timings_ms={"total": _ms(t_start)},
            skipped=True,
            image=None,
            tails=[],
        )


def nearest_points(points: np.ndarray, k: int, with_self: bool) -> np.ndarray:
    """Indices (N, k) of each of the ``points``' (N, 2; N > k) ``k`` nearest points, the
    point itself among them or not."""
    p = np.asarray(points, np.float32)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    if not with_self:
        np.fill_diagonal(d2, np.inf)
    return np.argpartition(d2, k, axis=1)[:, :k]


def flow_outliers(
    points: np.ndarray, steps: np.ndarray, neighbours: int, threshold: float
) -> np.ndarray:
    """Mask of the points (N, 2) whose step (N, 2) differs by more than ``threshold`` px
    from the median step of their ``neighbours`` nearest points (itself included); all
    False with fewer than ``neighbours + 2`` points."""
    n = len(points)
    if n < neighbours + 2:
        return np.zeros(n, bool)
    near = nearest_points(points, neighbours + 1, with_self=True)
    median = np.median(np.asarray(steps, np.float32)[near], axis=1)
    return np.linalg.norm(steps - median, axis=1) > threshold


def neighbour_flow(anchor: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Each track's ``anchor`` position (N, 2) moved by the median displacement from the
    anchor to ``current`` of its NEIGHBOUR_START_K nearest other tracks (float32; NaN with
    too few tracks)."""
    if len(anchor) <= NEIGHBOUR_START_K:
        return np.full((len(anchor), 2), np.nan, np.float32)
    near = nearest_points(anchor, NEIGHBOUR_START_K, with_self=False)
    return (anchor + np.median((current - anchor)[near], axis=1)).astype(np.float32)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
