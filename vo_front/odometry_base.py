"""Configuration and result of :mod:`vo_front.odometry`, and the map state that the odometry
and its initialiser (:mod:`vo_front.odometry_init`) share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.so3 import se3_inverse

__all__ = ["OdometryConfig", "OdometryResult"]


@dataclass
class OdometryConfig:
    """Thresholds of the odometry; pixel values are at the camera's focal length."""

    ransac_threshold_px: float = 1.0  # essential-matrix (MAGSAC) inlier threshold
    epipolar_outlier_px: float = 2.0  # Sampson distance to that E flagging a track (~3 sigma)
    pnp_threshold_px: float = 2.0  # PnP RANSAC inlier threshold
    outlier_threshold_px: float = 3.0  # landmark reprojection error that flags a track
    init_gate_parallax_deg: float = 0.5  # rotation-fit residual before trying to initialise
    init_min_parallax_deg: float = 1.5  # median ray angle of the first landmarks to accept
    init_min_landmarks: int = 40  # triangulated points needed to accept an initialisation
    # accept a translation only where the rotation-only fit's residual sigma is this many
    # times the essential fit's (a pure rotation with drifting tracks can pass degree gates)
    init_min_model_ratio: float = 4.0
    init_max_frames: int = 60  # frames kept while waiting for parallax
    # the first two-view pose: RANSAC's, the previous frame's refined, or one refined from the
    # rotation-only fit, whichever fits best (RANSAC's can sit in a wrong local minimum)
    init_multistart: bool = True
    # rival two-view poses within this factor of the chosen one's median Sampson error make
    # their own first map, checked against the whole window (0: off)
    init_multiview_ratio: float = 1.5
    init_multiview_min_deg: float = 5.0  # least translation angle of a rival to the poses tried
    init_multiview_margin: float = 0.8  # a rival map wins where its window fit is below this x
    keyframe_parallax_deg: float = 1.0  # median parallax vs last keyframe for a new keyframe
    keyframe_track_ratio: float = 0.65  # new keyframe when fewer of its landmarks remain
    keyframe_max_gap: int = 20  # frames between keyframes at most (when moving)
    triangulation_parallax_deg: float = 0.75  # least ray angle of a new landmark
    triangulation_max_error_px: float = 2.0  # largest reprojection error of a new landmark
    # track noise the thresholds above assume; noisier tracks scale them by noise / this (<= 4x)
    nominal_noise_px: float = 0.5
    adaptive_thresholds: bool = True  # scale the pixel thresholds with the measured noise
    min_pnp_points: int = 12  # fewer 2-D/3-D inliers means "lost"
    min_tracks: int = 15  # fewer tracks means "lost"
    stationary_flow_px: float = 1.0  # median flow vs last keyframe below this: stationary
    rotation_parallax_px: float = 1.0  # no map yet: rotation-only fit residual below this
    rotation_max_baseline: float = 0.005  # mapped: camera moved less than this x median depth
    rotation_min_deg: float = 0.5  # least rotation of a "rotation" frame
    rotation_fallback_px: float = 2.0  # PnP failed: rotation about the keyframe if this fits
    # in that fallback the centre moves on at the last frames' velocity, so tracks keep a
    # baseline for the map refill (False: it stays at the keyframe's)
    fallback_velocity: bool = True
    init_bundle_adjust: bool = True  # bundle-adjust every frame of the initialisation window
    init_window_keyframes: int = 3  # frames of that window also made keyframes (multi-view start)
    relocalize_after_smoothing: bool = True  # PnP again the frames since the last keyframe
    # fewer tracked points with a landmark than this: triangulate the others from their first
    # view and the previous frame before PnP (a fast pan outruns keyframe triangulation)
    refill_min_landmarks: int = 80
    # least ray angle of a refill landmark, where the camera moved tan(angle) x the scene depth
    # since the track's first view (else the keyframe angle: turning in place it is noise)
    refill_parallax_deg: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "ransac_threshold_px",
            "epipolar_outlier_px",
            "pnp_threshold_px",
            "outlier_threshold_px",
            "triangulation_max_error_px",
            "init_min_model_ratio",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"OdometryConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.min_pnp_points < 6 or self.min_tracks < 5 or self.init_min_landmarks < 5:
            raise ValueError(
                "OdometryConfig: min_pnp_points must be >= 6 and min_tracks, init_min_landmarks"
                f" >= 5; got {self.min_pnp_points}, {self.min_tracks}, {self.init_min_landmarks}"
            )
        if self.init_max_frames < 1:
            raise ValueError(
                f"OdometryConfig.init_max_frames must be >= 1, got {self.init_max_frames}"
            )
        if self.init_multiview_ratio < 0 or not 0 < self.init_multiview_margin <= 1:
            raise ValueError(
                "OdometryConfig: init_multiview_ratio must be >= 0 and init_multiview_margin in"
                f" (0, 1]; got {self.init_multiview_ratio}, {self.init_multiview_margin}"
            )


@dataclass
class OdometryResult:
    """What :meth:`Odometry.update` returns for one frame."""

    pose: np.ndarray  # (4,4) world_T_camera
    inliers: np.ndarray  # (N,) bool per input track; False = geometric outlier
    is_keyframe: bool
    state: str  # "initializing" | "tracking" | "stationary" | "rotation" | "lost"
    landmark_ids: np.ndarray  # (M,) int64
    landmarks: np.ndarray  # (M,3) float64 world points
    num_inliers: int
    message: str
    timings_ms: dict[str, float]


@dataclass
class FrameRecord:
    """One frame's pose as the odometry keeps it."""

    timestamp: float
    pose: np.ndarray  # world_T_camera at the time of the update
    keyframe: int | None = None  # keyframe key when it is one
    ref: int | None = None  # keyframe key the relative pose refers to
    rel: np.ndarray | None = None  # ref_T_camera


@dataclass
class KeyframeRecord:
    """A keyframe: its frame, its (smoothed) pose and the tracks it saw."""

    frame: int
    pose: np.ndarray  # world_T_camera, updated by the smoother
    ids: np.ndarray  # observed track ids (inliers)
    normalized: np.ndarray  # (M,2)
    moving: bool = True  # made while translating (False: rotation / fallback keyframes)


# one frame's view: (frame index, track ids, normalised xy)
View = tuple[int, np.ndarray, np.ndarray]


@dataclass
class MapState:
    """Frames, keyframes and landmarks so far, and the initialisation window waiting for a map.

    The odometry and its initialiser read and write the same instance.
    """

    # keyframes this many keys older than the newest keep only their pose (not their tracks)
    keep_observations: int
    frames: list[FrameRecord] = field(default_factory=list)  # every frame, in order
    keyframes: dict[int, KeyframeRecord] = field(default_factory=dict)  # by key
    next_key: int = 0  # key of the next keyframe
    landmarks: dict[int, np.ndarray] = field(default_factory=dict)  # track id -> world point
    # landmarks of ended tracks that a keyframe with observations still saw (Odometry.finish)
    archive: dict[int, np.ndarray] = field(default_factory=dict)
    map_start: int = 0  # key of the current map's first keyframe
    # track id without a landmark -> (frame index, normalised xy) of its first view
    first_view: dict[int, tuple[int, np.ndarray]] = field(default_factory=dict)
    last_pose: np.ndarray = field(default_factory=lambda: np.eye(4))  # the last frame's pose
    initialized: bool = False  # a map exists
    init_key: int | None = None  # first keyframe of the initialisation window
    pending: list[View] = field(default_factory=list)  # frames waiting since it
    scale_hint: float | None = None  # map units per second of the lost map
    reinit_note: str = ""  # set while reinitialising after a loss

    def add_frame(self, timestamp: float, pose: np.ndarray, ref: int | None) -> FrameRecord:
        """Append a frame at ``pose``, relative to keyframe ``ref`` when given."""
        rel = None
        if ref is not None:
            rel = se3_inverse(self.keyframes[ref].pose) @ pose
        f = FrameRecord(timestamp, pose.copy(), None, ref, rel)
        self.frames.append(f)
        return f

    def new_keyframe(self, index: int, pose: np.ndarray, ids: np.ndarray, nrm: np.ndarray) -> int:
        """Make frame ``index`` a keyframe seeing tracks ``ids`` at ``nrm``; returns its key."""
        key = self.next_key
        self.next_key += 1
        self.keyframes[key] = KeyframeRecord(index, pose.copy(), ids.copy(), nrm.copy())
        self.frames[index].keyframe = key
        cleared = False
        for old in [k for k in self.keyframes if k < key - self.keep_observations]:
            kf = self.keyframes[old]
            cleared |= len(kf.ids) > 0
            kf.ids, kf.normalized = kf.ids[:0], kf.normalized[:0]
        if cleared and key % 10 == 0:  # the archive keeps what a kept keyframe saw
            seen = [kf.ids for kf in self.keyframes.values() if len(kf.ids)]
            keep = set(np.concatenate(seen).tolist()) if seen else set()
            self.archive = {t: X for t, X in self.archive.items() if t in keep}
        return key

    def last_keyframe(self) -> KeyframeRecord:
        return self.keyframes[self.next_key - 1]

    def frame_pose(self, f: FrameRecord) -> np.ndarray:
        """Best pose of ``f``: its smoothed keyframe's, or its relative pose composed onto it."""
        if f.keyframe is not None and f.keyframe in self.keyframes:
            return self.keyframes[f.keyframe].pose.copy()
        if f.ref is not None and f.ref in self.keyframes and f.rel is not None:
            return self.keyframes[f.ref].pose @ f.rel
        return f.pose.copy()

    def reprojection_errors(self, world_T_camera, ids, nrm) -> tuple[np.ndarray, np.ndarray]:
        """Which of the tracks ``ids`` have a landmark (mask), and those landmarks' distance
        from ``nrm`` in the camera at ``world_T_camera`` (normalised units; inf behind it)."""
        mapped = np.array([int(i) in self.landmarks for i in ids], dtype=bool)
        if not mapped.any():
            return mapped, np.zeros(0)
        X = np.stack([self.landmarks[int(i)] for i in ids[mapped]])
        cTw = se3_inverse(world_T_camera)
        proj = X @ cTw[:3, :3].T + cTw[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(proj[:, :2] / proj[:, 2:3] - nrm[mapped], axis=1)
        return mapped, np.where(proj[:, 2] > 0, err, np.inf)

    def remember_first_views(self, ids, nrm, inliers, frame: int | None = None) -> None:
        """Frame ``frame`` (default: the one about to be added) is the first view of the
        ``inliers`` tracks that have neither a landmark nor a first view."""
        frame = len(self.frames) if frame is None else frame
        for j in np.flatnonzero(inliers):
            tid = int(ids[j])
            if tid not in self.landmarks and tid not in self.first_view:
                self.first_view[tid] = (frame, nrm[j].copy())

    def forget_map(self) -> None:
        """Drop the landmarks, the first views and the initialisation window (tracking was
        lost); the frames and keyframes stay."""
        self.landmarks = {}
        self.archive = {}
        self.initialized = False
        self.init_key = None
        self.pending = []
        self.first_view = {}


def match_ids(ids_a: np.ndarray, ids_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``ia, ib`` with ``ids_a[ia] == ids_b[ib]``."""
    _, ia, ib = np.intersect1d(ids_a, ids_b, assume_unique=True, return_indices=True)
    return ia, ib
