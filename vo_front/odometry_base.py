"""Configuration, result and bookkeeping records of :mod:`vo_front.odometry`, and the small
pose helpers its parts share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry.smoother import SmootherConfig

__all__ = ["OdometryConfig", "OdometryResult"]


@dataclass
class OdometryConfig:
    """Thresholds of the odometry; pixel values are at the camera's focal length."""

    ransac_threshold_px: float = 1.0  # essential-matrix (MAGSAC) threshold
    epipolar_outlier_px: float = 2.0  # Sampson distance to that E flagging a track (~3 sigma)
    pnp_threshold_px: float = 2.0  # PnP RANSAC inlier threshold
    outlier_threshold_px: float = 3.0  # landmark reprojection error that flags a track
    init_gate_parallax_deg: float = 0.5  # rotation-fit residual before trying to initialise
    init_min_parallax_deg: float = 1.5  # median ray angle of the first landmarks to accept
    init_min_landmarks: int = 40  # triangulated points needed to accept an initialisation
    # model selection: accept a translation only if the rotation-only fit's residual is this
    # many times the essential fit's (robust sigmas in px over all matched tracks); a pure
    # rotation gives ~1 with white noise, 2-4 with the drift of 80-120 frame long KLT tracks
    # at 160x120; real starts measured 9 (rendered), 10 (TUM), 50 (KITTI)
    init_min_model_ratio: float = 4.0
    init_max_frames: int = 60  # frames kept while waiting for parallax
    # the two-view pose of the initialisation: RANSAC's or the previous frame's (refined),
    # whichever fits better (median Sampson error), replaced where one refined from the
    # rotation-only fit fits twice as well. At a small baseline RANSAC's pose can sit in a
    # local minimum, or jump to a wrong pose that fits almost as well, with its translation
    # tens of degrees off
    init_multistart: bool = True
    # multi-view check of that choice: every other candidate within this factor of its median
    # Sampson error (and with its translation more than init_multiview_min_deg away) makes
    # its own first map, kept where the window's frames fit it better than margin x the
    # chosen map (0: off). Rendered fast tuning seed 27 (learned): 0.45 -> 0.32 % of the
    # path; with no margin KLT's fast seed 28 swapped one wrong map for a worse one
    init_multiview_ratio: float = 1.5
    init_multiview_min_deg: float = 5.0
    init_multiview_margin: float = 0.8
    keyframe_parallax_deg: float = 1.0  # median parallax vs last keyframe for a new keyframe
    keyframe_track_ratio: float = 0.65  # new keyframe when fewer of its landmarks remain
    keyframe_max_gap: int = 20  # frames between keyframes at most (when moving)
    triangulation_parallax_deg: float = 0.75  # least ray angle of a new landmark
    triangulation_max_error_px: float = 2.0
    # thresholds above assume tracks good to ~this (px); with noisier tracks (PnP residuals
    # tell) they all scale up by the measured noise / this, up to 4x
    nominal_noise_px: float = 0.5
    adaptive_thresholds: bool = True
    min_pnp_points: int = 12  # fewer 2-D/3-D inliers means "lost"
    min_tracks: int = 15  # fewer tracks means "lost"
    stationary_flow_px: float = 1.0  # median flow vs last keyframe below this: stationary
    rotation_parallax_px: float = 1.0  # no map yet: rotation-only fit residual below this
    rotation_max_baseline: float = 0.005  # mapped: camera moved less than this x median depth
    rotation_min_deg: float = 0.5
    rotation_fallback_px: float = 2.0  # PnP failed: rotation about the keyframe if this fits
    # in that fallback the camera centre moves on at the last frames' velocity, so tracks keep
    # a baseline and the map refill can triangulate them (False: the centre stays at the
    # keyframe's, and in a fast pan the map starves until tracking is lost)
    fallback_velocity: bool = True
    init_bundle_adjust: bool = True  # bundle-adjust every frame of the initialisation window
    init_window_keyframes: int = 3  # frames of that window also made keyframes (multi-view start)
    relocalize_after_smoothing: bool = True  # PnP again the frames since the last keyframe
    # fewer tracked points with a landmark than this: triangulate the others from their first
    # view and the previous frame before PnP (fast pans outrun keyframe triangulation).
    # Rendered fast tuning seeds 1-3, learned ATE (m): off 0.255 / 0.542 / 0.017 (KLT lost 3
    # frames), 40: 0.044 / 0.026 / 0.017 (1 lost), 80: 0.033 / 0.020 / 0.017 (none lost);
    # on seeds 6-8, rendered later, mixed (docs/vo_experiments.md)
    refill_min_landmarks: int = 80
    # least ray angle of a refill landmark, used where the camera moved at least tan(angle)
    # x the scene depth since the track's first view (else the keyframe angle: turning in
    # place, low angles are track noise). Fast pans of a far scene starve the map at 0.75
    refill_parallax_deg: float = 0.3
    use_smoother: bool = True
    smoother: SmootherConfig = field(default_factory=SmootherConfig)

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
class _Frame:
    timestamp: float
    pose: np.ndarray  # world_T_camera at the time of the update
    keyframe: int | None = None  # keyframe key when it is one
    ref: int | None = None  # keyframe key the relative pose refers to
    rel: np.ndarray | None = None  # ref_T_camera


@dataclass
class _Keyframe:
    frame: int
    pose: np.ndarray  # world_T_camera, updated by the smoother
    ids: np.ndarray  # observed track ids (inliers)
    normalized: np.ndarray  # (M,2)
    moving: bool = True  # made while translating (False: rotation / fallback keyframes)


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def _angle_deg(R: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _match(ids_a: np.ndarray, ids_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``ia, ib`` with ``ids_a[ia] == ids_b[ib]``."""
    _, ia, ib = np.intersect1d(ids_a, ids_b, assume_unique=True, return_indices=True)
    return ia, ib
