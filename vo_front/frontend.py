"""The visual-odometry front-end: frames in, tracks with persistent ids and poses out.

One call of `Frontend.process` per frame::

    image -> tracker.prepare          (backbone / pyramid, once; kept as next "previous")
          -> tracker.track            (live tracks from the anchor or the previous frame;
                                       the learned tracker also polishes from each track's
                                       constant-velocity position)
          -> border fallback          (learned tracker: tracks near the image edge by KLT)
          -> end rejected tracks      (occluded / low confidence / fb failed / left image)
          -> re-detection             (tracker.detect where tracks were lost; anchored:
                                       on the frame that becomes the next anchor, and
                                       between anchors where content enters at the edge)
          -> undistort -> Odometry.update (essential matrix RANSAC, PnP, smoother)
          -> end geometric outliers
          -> FrameResult

Anchored tracking (the default for the learned tracker, off for KLT): tracks are moved
from an *anchor* frame straight into the current frame, not chained frame to frame, so
the tracker's per-step error does not accumulate, and one tracker call per frame moves
them all. New tracks are detected on the frame that becomes the next anchor (every
``anchor_max_age`` frames, or sooner when fewer than ``anchor_min_share`` of the anchor's
tracks are left). Until then the tracks that end are not replaced, except at the image
edge where the flow brings new content into view: tracks born there (``entry_band``) are
moved by KLT until the next anchor, so that they start when their region appears.

New tracks are detected before the odometry step so that their first observation
(this frame) reaches the odometry; the regions freed by this frame's outliers are
refilled at the next re-detection.

Bad frames do not stop the front-end: a frame of the wrong size or with a timestamp not
after the previous frame's is skipped (the result has ``skipped=True``, no pose and a
message; tracks survive to the next frame); a black or textureless frame ends every
track, the odometry sees no points and says so in its state, and tracking restarts from
fresh detections when texture returns.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from geometry.camera import Camera
from tracker.base import Tracker, TrackStatus, edge_distance
from vo_front.config import FrontendConfig, VOConfig
from vo_front.errors import VoFrontError
from vo_front.odometry import Odometry
from vo_front.redetect import entering, redetect
from vo_front.tracks import EndedTracks, EndReason, TrackTable

__all__ = ["FrameResult", "Frontend", "FrontendConfig", "Tracks"]

_STATUS_REASON = {
    int(TrackStatus.OCCLUDED): EndReason.OCCLUDED,
    int(TrackStatus.LOW_CONFIDENCE): EndReason.LOW_CONFIDENCE,
    int(TrackStatus.FB_FAILED): EndReason.FB_FAILED,
    int(TrackStatus.INVALID): EndReason.INVALID,
}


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
        """Mask of the tracks born in this frame."""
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
        config: VOConfig | None = None,
        *,
        tracker: Tracker | None = None,
        odometry: Odometry | None = None,
    ) -> None:
        """``tracker`` / ``odometry`` replace the ones built from ``config`` (e.g. to share
        loaded weights between runs)."""
        self.camera = camera
        if config is not None and not isinstance(config, VOConfig):
            raise VoFrontError(
                f"Frontend: config must be a vo_front.config.VOConfig, got "
                f"{type(config).__name__}; front-end settings go in VOConfig(frontend=...)"
            )
        self.config = config or VOConfig()
        fc = self.config.frontend
        if tracker is None:
            from tracker.registry import create_tracker

            tc = self.config.tracker
            tracker = create_tracker(tc.name, config=tc.selected)
        self.tracker = tracker
        if odometry is None:
            odometry = Odometry(camera, self.config.odometry, self.config.smoother)
        self.odometry = odometry
        self.table = TrackTable(fc.max_history)
        self.anchored = (tracker.name != "klt") if fc.anchored is None else fc.anchored
        self._anchor = None  # anchor frame's features (anchored tracking)
        self._anchor_age = 0
        self._anchor_tracks = 0  # live tracks when the anchor was taken
        self._prev = None  # previous frame's features
        self._border_klt = None
        if fc.border_band is not None and tracker.border_fallback:
            from tracker.klt import KLTTracker

            self._border_klt = KLTTracker()
        self._klt_ids = np.zeros(0, np.int64)  # KLT moves these until the next anchor
        self._index = 0
        self._last_timestamp: float | None = None
        self._worker: ThreadPoolExecutor | None = None  # made by the first `prefetch`
        self._pending: deque[tuple[np.ndarray, Future]] = deque()  # (grey image, its prepare)

    @property
    def border_fallback(self) -> bool:
        """Whether tracks near the image edge are moved by KLT (FrontendConfig.border_band)."""
        return self._border_klt is not None

    @property
    def entry_births(self) -> bool:
        """Whether new tracks start between anchors where content enters (entry_band)."""
        entry_band = self.config.frontend.entry_band
        return self.anchored and self._border_klt is not None and entry_band is not None

    @property
    def frame_index(self) -> int:
        """Index the next processed frame will get."""
        return self._index

    def trajectory(self):
        """The odometry's trajectory so far (geometry.trajectory.Trajectory)."""
        return self.odometry.trajectory()

    def finish(self) -> str:
        """The end of a run: the odometry's bundle adjustment of its whole map
        (`Odometry.finish`), after which `trajectory` is the final estimate; returns a note
        ("" for an odometry without one)."""
        finish = getattr(self.odometry, "finish", None)  # a stand-in may have none
        return finish() if finish is not None else ""

    def skip(self, timestamp: float, message: str) -> FrameResult:
        """Record a frame that could not be read (no pose; live tracks carry over)."""
        index = self._index
        self._index += 1
        return self._skipped(index, timestamp, message, time.perf_counter())

    def prefetch(self, image: np.ndarray) -> Future | None:
        """Start ``tracker.prepare`` of ``image``, a frame that a coming `process` call gets,
        in a worker thread: a two-stage pipeline. Called for frame i + 1 before `process` of
        frame i, the backbone of the next frame runs on another core while this thread
        tracks, estimates and logs the current one. The results are the same as without it;
        `process` of an image that was not prefetched prepares it itself. At most two
        frames wait (the one being processed next and the one after). Returns the worker's
        future (None for an image that `process` will reject)."""
        try:
            grey = _to_grey(image, self._index + len(self._pending))
        except VoFrontError:
            return None  # `process` reports it
        if grey is image:
            grey = grey.copy()  # the caller may reuse its buffer for the frame after
        if self._worker is None:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vo-prepare")
        while len(self._pending) >= 2:
            self._drop_oldest()
        future = self._worker.submit(self.tracker.prepare, grey)
        self._pending.append((grey, future))
        return future

    def close(self) -> None:
        """Stop the `prefetch` worker thread (a later `prefetch` starts a new one)."""
        while self._pending:
            self._drop_oldest()
        if self._worker is not None:
            self._worker.shutdown(wait=True)
            self._worker = None

    def _drop_oldest(self) -> None:
        _, future = self._pending.popleft()
        if not future.cancel():
            future.exception()  # wait for it; the error of a frame never processed is moot

    def _prepare(self, grey: np.ndarray):
        """The tracker's features of ``grey``: the `prefetch` result when it was this image
        (earlier prefetched frames that were never processed are dropped)."""
        for k, (image, _) in enumerate(self._pending):
            if image.shape == grey.shape and np.array_equal(image, grey):
                for _ in range(k):
                    self._drop_oldest()
                return self._pending.popleft()[1].result()
        return self.tracker.prepare(grey)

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
        feats = self._prepare(grey)  # with `prefetch`: the wait for the worker
        timings["prepare"] = _ms(t)

        notes: list[str] = []
        ended: list[EndedTracks] = []
        fc = self.config.frontend
        textureless = float(grey.std()) < fc.min_texture
        t = time.perf_counter()
        if textureless:
            notes.append(f"frame {index} has no texture (grey std {grey.std():.2f}); tracks lost")
            ended.append(self.table.clear(EndReason.RESET))
            self._anchor = None
        elif self._prev is not None and len(self.table):
            pts, status, conf = self._track(feats)
            ended.append(self._end_rejected(pts, status, conf))
        timings["track"] = _ms(t)

        t = time.perf_counter()
        new_anchor = self.anchored and self._new_anchor_due()
        if not textureless and (new_anchor or not self.anchored):
            found = redetect(self.tracker, feats, self.table.points, fc.redetect)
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
        if self.anchored and self._anchor is not None:
            guesses = (table.points + table.velocity).astype(np.float32)
            guesses[table.age < 2] = np.nan  # no velocity yet
            out = self.tracker.track(self._anchor, table.anchor, feats, guesses=guesses)
        else:
            out = self.tracker.track(self._prev, table.points, feats)
        if self._border_klt is None:
            return out.points, out.status, out.confidence
        return self._border_fallback(feats, out.points, out.status, out.confidence)

    def _border_fallback(
        self, feats, points: np.ndarray, status: np.ndarray, confidence: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tracker's output with the tracks near the image edge (FrontendConfig.border_band)
        and the entry births (until the next anchor) moved by KLT from the previous frame
        instead, on the features' ``image`` (what the tracker saw: the learned tracker's may be
        denoised)."""
        table = self.table
        shape = (self.camera.height, self.camera.width)
        band = float(self.config.frontend.border_band)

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

    def _entry_births(self, feats) -> None:
        """New tracks where the flow brings new content in at the edge (FrontendConfig.
        entry_band); KLT moves them until the next anchor gives them an anchor position."""
        table, fc = self.table, self.config.frontend
        found = redetect(self.tracker, feats, table.points, fc.redetect, edge_band=fc.entry_band)
        if not len(found):
            return
        moved = ~table.is_new & (table.age >= 2)
        shape = (self.camera.height, self.camera.width)
        keep = entering(
            found.points,
            table.points[moved],
            table.velocity[moved],
            shape,
            fc.entry_max_flow,
        )
        if keep.any():
            self._klt_ids = np.union1d(self._klt_ids, table.add(found.points[keep]))

    def _new_anchor_due(self) -> bool:
        """This frame becomes the anchor: none yet, the anchor is old, or too few tracks."""
        fc = self.config.frontend
        return (
            self._anchor is None
            or self._anchor_age + 1 >= fc.anchor_max_age
            or np.isfinite(self.table.anchor[:, 0]).sum()
            < fc.anchor_min_share * max(self._anchor_tracks, 1)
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


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
