"""Monocular odometry on persistent tracks: initialisation, PnP tracking, keyframes, smoothing.

``Odometry.update`` takes one frame's tracks (persistent ids, pixels, undistorted normalised
coordinates) and returns the frame's ``world_T_camera`` with an outlier mask. Per frame:

1. essential matrix (MAGSAC) against the previous frame: tracks far from it are outliers;
2. before a map exists, once the rotation-compensated parallax passes a cheap gate, E +
   recoverPose (adaptive inlier threshold, Sampson refinement) against the oldest frame of the
   initialisation window that still shares enough tracks; accepted when the median ray angle
   of the triangulated points is large enough and the essential fit explains the tracks clearly
   better (in pixels) than a rotation-only fit does (model selection: a pure rotation with
   noisy or drifting tracks passes degree-based gates at a short focal length). The first
   baseline is the unit of length (after a loss: the previous map's speed). Every window
   frame is then posed by PnP (the map is extended backwards for short tracks), the window is
   bundle-adjusted and anchored at its first frame, and a few window frames join the first
   smoother window;
3. afterwards, PnP (RANSAC + LM refinement) against the landmarks gives the pose, so one scale
   is carried along the sequence; landmark reprojection and, for tracks without a landmark,
   the epipolar geometry to their first view flag more outliers. All pixel thresholds scale
   with the track noise measured from the PnP residuals. When few tracked points have a
   landmark (a fast pan outruns keyframe triangulation: tracks die before two keyframes see
   them), the others are first triangulated between their first view and the previous frame,
   both posed (down to a 0.3 deg ray angle where the camera moved enough for it at the
   scene's depth), so the map keeps its scale instead of being lost and re-initialised;
4. a keyframe is made on parallax, track loss or a frame gap; new landmarks are triangulated
   there from their oldest keyframe observation, the gtsam fixed-lag smoother
   (:mod:`geometry.smoother`) refines keyframe poses and landmarks, and the frames since the
   previous keyframe are re-localised against the smoothed landmarks;
5. tiny flow against the keyframe is "stationary" (the keyframe's pose is kept); turning with a
   camera centre that stays put (relative to the scene depth) is "rotation" (with too few
   landmarks for PnP: the fitted rotation, the centre moving on at the last frames' velocity,
   so a fast pan keeps a baseline for the map refill); too few tracks / PnP inliers is
   "lost": the last pose is kept and a new map is initialised from there. While fewer than
   ``min_tracks`` tracks exist (a covered lens, blank frames) nothing is initialised and no
   keyframe is made: the state stays "lost" until tracks come back. Last line of defence: an
   internal KeyError/IndexError (a bug) never escapes ``update``; what the frame added is
   undone and it is "lost" with an "internal error" message, as after a tracking loss.

``trajectory()`` returns every frame's best pose: smoothed keyframes, non-keyframes as their
relative pose to their keyframe composed onto its smoothed pose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from geometry import epipolar
from geometry.smoother import KeyframeSmoother, SmootherConfig, bundle_adjust

__all__ = ["Odometry", "OdometryConfig", "OdometryResult"]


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
    # on seeds 6-8, rendered later, mixed (README, Visual odometry)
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


class Odometry:
    """Frame-by-frame monocular odometry; see the module docstring."""

    def __init__(self, camera, config: OdometryConfig | None = None):
        self.camera = camera
        self.config = config or OdometryConfig()
        K = np.asarray(getattr(camera, "K", None), dtype=np.float64)
        if K.shape != (3, 3) or not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(
                "Odometry: camera must be a geometry.camera.Camera with a 3x3 K and positive "
                f"focal lengths, got {type(camera).__name__}"
            )
        self.focal = float(0.5 * (K[0, 0] + K[1, 1]))
        self._Kn = np.diag([self.focal, self.focal, 1.0])  # PnP on normalised * focal
        self._frames: list[_Frame] = []
        self._keyframes: dict[int, _Keyframe] = {}
        self._next_kf = 0
        self._landmarks: dict[int, np.ndarray] = {}  # track id -> world point
        self._state = "initializing"
        self._coasting = False  # the last frame's centre was extrapolated (fallback_velocity)
        self._scene_depth = np.inf  # median landmark depth at the last PnP pose
        self._initialized = False
        self._init_kf: int | None = None
        self._pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # frames before init
        self._recent: list[tuple[int, np.ndarray, np.ndarray]] = []  # frames since keyframe
        self._first_view: dict[int, tuple[int, np.ndarray]] = {}  # unmapped track -> frame, xy
        self._noise_px = self.config.nominal_noise_px  # running estimate of the track noise
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._last_pose = np.eye(4)
        self._smoother: KeyframeSmoother | None = None
        self._scale_hint: float | None = None  # metres per second of the lost map
        self._reinit_note = ""

    # ------------------------------------------------------------------ public API
    def update(
        self,
        timestamp: float,
        track_ids: np.ndarray,
        pixels: np.ndarray,
        normalized: np.ndarray,
    ) -> OdometryResult:
        """Process one frame's tracks; see :class:`OdometryResult`."""
        ids, px, nrm = self._check(track_ids, pixels, normalized)
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        inliers = np.all(np.isfinite(nrm), axis=1)
        # epipolar outlier mask against the previous frame
        if self._prev is not None:
            ia, ib = _match(self._prev[0], ids)
            tic = time.perf_counter()
            if len(ia) >= epipolar.MIN_ESSENTIAL_POINTS:
                thr = self.config.ransac_threshold_px * self._k
                ess = epipolar.estimate_essential(self._prev[1][ia], nrm[ib], thr, self.focal)
                if ess.success:
                    err = epipolar.sampson_error(ess.E, self._prev[1][ia], nrm[ib])
                    bad = ~(np.abs(err) * self.focal < self.config.epipolar_outlier_px * self._k)
                    inliers[ib[bad]] = False
            timings["essential"] = 1e3 * (time.perf_counter() - tic)
        index, next_kf = len(self._frames), self._next_kf
        try:
            if not self._initialized:
                result = self._initialize(index, timestamp, ids, nrm, inliers.copy(), timings)
            else:
                result = self._track(index, timestamp, ids, nrm, inliers.copy(), timings)
        except (KeyError, IndexError) as exc:  # last line of defence: never crash on a frame
            result = self._reset_after_error(index, next_kf, timestamp, ids, nrm, inliers, exc)
        self._prev = (ids[result.inliers], nrm[result.inliers])
        self._last_pose = result.pose
        timings["total"] = 1e3 * (time.perf_counter() - t0)
        result.timings_ms = timings
        return result

    def trajectory(self):
        """Best (smoothed) ``world_T_camera`` of every frame so far."""
        from geometry.trajectory import Trajectory

        poses = np.stack([self._frame_pose(f) for f in self._frames]) if self._frames else None
        stamps = np.array([f.timestamp for f in self._frames], dtype=np.float64)
        if poses is None:
            poses = np.zeros((0, 4, 4))
        return Trajectory(stamps, poses)

    @property
    def state(self) -> str:
        return self._state

    @property
    def noise_px(self) -> float:
        """Running estimate of the track noise (px, per axis) from PnP residuals."""
        return self._noise_px

    @property
    def _k(self) -> float:
        """Factor on the pixel thresholds for the measured track noise (1 for good tracks)."""
        if not self.config.adaptive_thresholds:
            return 1.0
        return float(np.clip(self._noise_px / self.config.nominal_noise_px, 1.0, 4.0))

    # ------------------------------------------------------------------ input checks
    @staticmethod
    def _check(track_ids, pixels, normalized) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ids = np.asarray(track_ids)
        if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(
                f"track_ids must be a 1-D integer array, got shape {ids.shape} dtype {ids.dtype}"
            )
        n = len(ids)
        px = np.asarray(pixels, dtype=np.float64)
        nrm = np.asarray(normalized, dtype=np.float64)
        for name, arr in (("pixels", px), ("normalized", nrm)):
            if arr.shape != (n, 2):
                raise ValueError(
                    f"{name} must have shape ({n}, 2) to match track_ids, got {arr.shape}"
                )
        if len(np.unique(ids)) != n:
            raise ValueError("track_ids must be unique within a frame; pass one entry per track")
        return ids.astype(np.int64), px, nrm

    # ------------------------------------------------------------------ poses
    def _frame_pose(self, f: _Frame) -> np.ndarray:
        if f.keyframe is not None and f.keyframe in self._keyframes:
            return self._keyframes[f.keyframe].pose.copy()
        if f.ref is not None and f.ref in self._keyframes and f.rel is not None:
            return self._keyframes[f.ref].pose @ f.rel
        return f.pose.copy()

    def _add_frame(self, timestamp: float, pose: np.ndarray, ref: int | None) -> _Frame:
        rel = None
        if ref is not None:
            rel = _inv(self._keyframes[ref].pose) @ pose
        f = _Frame(timestamp, pose.copy(), None, ref, rel)
        self._frames.append(f)
        return f

    def _new_keyframe(self, index: int, pose: np.ndarray, ids: np.ndarray, nrm: np.ndarray) -> int:
        key = self._next_kf
        self._next_kf += 1
        self._keyframes[key] = _Keyframe(index, pose.copy(), ids.copy(), nrm.copy())
        self._frames[index].keyframe = key
        window = self.config.smoother.lag_keyframes + 2
        for old in [k for k in self._keyframes if k < key - 10 * window]:
            kf = self._keyframes[old]  # keep only the pose of old keyframes
            kf.ids, kf.normalized = kf.ids[:0], kf.normalized[:0]
        return key

    def _last_keyframe(self) -> _Keyframe:
        return self._keyframes[self._next_kf - 1]

    def _result(self, pose, inliers, is_kf, state, message, timings) -> OdometryResult:
        self._state = state
        self._coasting = False  # set again by a coasting fallback after this
        lids = np.fromiter(self._landmarks.keys(), dtype=np.int64, count=len(self._landmarks))
        pts = np.stack([self._landmarks[i] for i in lids]) if len(lids) else np.zeros((0, 3))
        return OdometryResult(
            pose.copy(), inliers, is_kf, state, lids, pts, int(inliers.sum()), message, timings
        )

    # ------------------------------------------------------------------ initialisation
    def _initialize(self, index, timestamp, ids, nrm, inliers, timings) -> OdometryResult:
        cfg = self.config
        if inliers.sum() < cfg.min_tracks:  # blind: no keyframe, the window waits
            pose = self._last_pose.copy()
            self._add_frame(timestamp, pose, None)
            msg = (
                f"lost: {int(inliers.sum())} usable tracks of {cfg.min_tracks}; waiting for"
                " tracks to initialise"
            )
            return self._result(pose, inliers, False, "lost", msg, timings)
        if self._init_kf is None:
            pose = self._last_pose.copy()
            self._add_frame(timestamp, pose, None)
            self._init_kf = self._new_keyframe(index, pose, ids[inliers], nrm[inliers])
            note = self._reinit_note or "first keyframe; waiting for parallax"
            return self._result(pose, inliers, True, "initializing", note, timings)
        # the window holds at most init_max_frames frames, this one included: trim it before
        # the reference is chosen, so the reference (and every frame it is posed with) stays
        # in the window until the map is built from it
        keep = cfg.init_max_frames - 1
        self._pending = self._pending[-keep:] if keep else []
        ref = self._init_reference(ids, inliers)
        if ref is None:
            return self._restart_init(index, timestamp, ids, nrm, inliers, timings)
        ref_index, ref_ids, ref_nrm, ia, ib = ref
        ref_pose = self._frames[ref_index].pose
        n1, n2 = ref_nrm[ia], nrm[ib]
        rot = epipolar.fit_rotation(n1, n2)
        flow = np.median(np.linalg.norm(n1 - n2, axis=1)) * self.focal
        residual = np.median(rot.residual) * self.focal
        # pose while waiting: rotation only about the reference (never invented translation)
        pose = ref_pose.copy()
        if flow >= cfg.stationary_flow_px:
            pose[:3, :3] = ref_pose[:3, :3] @ rot.R.T
        self._add_frame(timestamp, pose, None)
        self._pending.append((index, ids[inliers].copy(), nrm[inliers].copy()))
        parallax_deg = np.rad2deg(residual / self.focal)
        if parallax_deg < cfg.init_gate_parallax_deg:
            state, what = "initializing", "too little parallax"
            if flow < cfg.stationary_flow_px:
                state, what = "stationary", "stationary"
            elif residual < cfg.rotation_parallax_px and _angle_deg(rot.R) > cfg.rotation_min_deg:
                state, what = "rotation", "rotation only"
            msg = (
                f"initializing: {what}, rotation-compensated parallax {parallax_deg:.2f} deg"
                f" of {cfg.init_gate_parallax_deg}"
            )
            return self._result(pose, inliers, False, state, msg, timings)
        tic = time.perf_counter()
        ess = epipolar.estimate_essential(n1, n2, cfg.ransac_threshold_px, self.focal)
        if not ess.success:
            return self._result(pose, inliers, False, "initializing", ess.message, timings)
        rel = epipolar.recover_pose(
            ess.E,
            n1,
            n2,
            ess.inliers,
            inlier_threshold=cfg.ransac_threshold_px / self.focal * 2,
            adaptive=True,
        )
        timings["essential"] = timings.get("essential", 0.0) + 1e3 * (time.perf_counter() - tic)
        if not rel.success:
            return self._result(pose, inliers, False, "initializing", rel.message, timings)
        sigma_e, sigma_r = self._model_sigmas(rel, n1, n2)
        if not sigma_r > cfg.init_min_model_ratio * sigma_e:
            state = "rotation" if _angle_deg(rot.R) > cfg.rotation_min_deg else "initializing"
            msg = (
                f"initializing: a rotation explains the tracks (residual sigma {sigma_r:.2f} px"
                f" vs {sigma_e:.2f} px with a translation, ratio below {cfg.init_min_model_ratio})"
            )
            return self._result(pose, inliers, False, state, msg, timings)
        scale, scale_note = self._init_scale(timestamp, self._frames[ref_index].timestamp)
        T21 = rel.T  # current_T_reference
        T21[:3, 3] *= scale
        tri = epipolar.triangulate(
            np.eye(4)[:3],
            T21[:3],
            n1,
            n2,
            cfg.triangulation_max_error_px / self.focal,
            cfg.triangulation_parallax_deg,
        )
        good = tri.valid & rel.inliers
        ray_angle = np.rad2deg(np.median(tri.parallax[rel.inliers & (tri.depth > 0)]))
        if not ray_angle >= cfg.init_min_parallax_deg:
            msg = (
                f"initializing: too little parallax, median ray angle {ray_angle:.2f} deg"
                f" of {cfg.init_min_parallax_deg}"
            )
            return self._result(pose, inliers, False, "initializing", msg, timings)
        if good.sum() < cfg.init_min_landmarks:
            msg = f"initializing: only {int(good.sum())} landmarks of {cfg.init_min_landmarks}"
            return self._result(pose, inliers, False, "initializing", msg, timings)
        # accept: the reference and the current frame are the first two keyframes of the map
        inliers[ib[~rel.inliers]] = False
        pose = ref_pose @ _inv(T21)
        pts_w = tri.points[good] @ ref_pose[:3, :3].T + ref_pose[:3, 3]
        for tid, X in zip(ref_ids[ia[good]], pts_w, strict=True):
            self._landmarks[int(tid)] = X
        # every frame of the window gets a pose: PnP, extending the map backwards in time
        poses = self._resolve_window({ref_index: ref_pose, index: pose}, ids, nrm, inliers)
        if cfg.init_bundle_adjust and len(poses) > 2:
            tic = time.perf_counter()
            poses = self._adjust_window(poses, ref_index, index, ids[inliers], nrm[inliers])
            timings["bundle_adjust"] = 1e3 * (time.perf_counter() - tic)
        kf0 = self._keyframes[self._init_kf]
        if kf0.frame != ref_index and kf0.frame in poses:
            # keep the window's first frame where it was (identity, or the pose before a loss)
            anchor = kf0.pose @ _inv(poses[kf0.frame])
            poses = {i: anchor @ T for i, T in poses.items()}
            R, t = anchor[:3, :3], anchor[:3, 3]
            self._landmarks = {tid: R @ X + t for tid, X in self._landmarks.items()}
        for i, T in poses.items():
            self._frames[i].pose = T.copy()
        if ref_index == kf0.frame:
            first = self._init_kf
        else:
            first = self._new_keyframe(ref_index, poses[ref_index], ref_ids, ref_nrm)
        self._keyframes[self._init_kf].pose = self._frames[kf0.frame].pose.copy()
        self._keyframes[first].pose = poses[ref_index].copy()
        # frames between the two become keyframes too (evenly spaced, as many as the lag
        # allows) so that the smoother starts with the window's multi-view constraints
        views = {i: (a, b) for i, a, b in self._pending}
        between = sorted(i for i in poses if ref_index < i < index and i in views)
        room = min(self.config.init_window_keyframes, self.config.smoother.lag_keyframes - 2)
        if len(between) > room:
            between = [between[int(j)] for j in np.linspace(0, len(between) - 1, room)]
        keys = [first]
        for i in between:
            keys.append(self._new_keyframe(i, poses[i], *views[i]))
        key = self._new_keyframe(index, poses[index], ids[inliers], nrm[inliers])
        keys.append(key)
        for i in poses:
            fr = self._frames[i]
            if fr.keyframe is None:
                ref_key = max((k for k in keys if self._keyframes[k].frame <= i), default=first)
                fr.ref = ref_key
                fr.rel = _inv(self._keyframes[ref_key].pose) @ fr.pose
        smsg = self._start_smoother(keys)
        if self.config.relocalize_after_smoothing:  # window frames follow the smoothed map
            self._recent = [v for v in self._pending if self._frames[v[0]].keyframe is None]
            self._relocalize_recent(index)
        self._recent = []
        self._pending = []
        self._initialized = True
        msg = (
            f"initialised: {int(good.sum())} landmarks, median ray angle {ray_angle:.2f} deg,"
            f" residual sigma {sigma_e:.2f} px vs {sigma_r:.2f} px rotation-only{scale_note}{smsg}"
        )
        self._reinit_note = ""
        return self._result(self._keyframes[key].pose, inliers, True, "tracking", msg, timings)

    def _init_reference(self, ids, inliers):
        """Oldest frame of the initialisation window sharing enough tracks with this frame.

        Candidates are the first keyframe and the frames seen since; returns ``(frame index,
        ids, normalized, ia, ib)`` with matches ``ids_ref[ia] == ids[ib]``, or None when even
        the newest candidate shares fewer than ``min_tracks``.
        """
        cfg = self.config
        kf0 = self._keyframes[self._init_kf]
        cands = [(kf0.frame, kf0.ids, kf0.normalized)] + self._pending
        need = max(cfg.min_tracks, int(1.5 * cfg.init_min_landmarks))
        good_ids = ids[inliers]
        best = None
        for index, rids, rnrm in cands:
            ia, jb = _match(rids, good_ids)
            ib = np.flatnonzero(inliers)[jb]
            if len(ib) >= need:
                return index, rids, rnrm, ia, ib
            if len(ib) >= cfg.min_tracks and (best is None or len(ib) > len(best[4])):
                best = (index, rids, rnrm, ia, ib)
        return best

    def _model_sigmas(self, rel, n1: np.ndarray, n2: np.ndarray) -> tuple[float, float]:
        """Robust track-noise sigmas (px) under the essential and the rotation-only model, over
        every finite match (no inlier selection, which would favour E): the Sampson distance is
        ~|N(0, s^2)| (median 0.674 s), the rotation's transfer error a 2-D error with noise in
        both views (median 1.665 s)."""
        m = np.all(np.isfinite(n1), axis=1) & np.all(np.isfinite(n2), axis=1)
        E = epipolar.essential_from_pose(rel.R, rel.t)
        sampson = np.abs(epipolar.sampson_error(E, n1[m], n2[m]))
        sigma_e = float(np.median(sampson)) * self.focal / 0.6745
        sigma_r = float(np.median(epipolar.fit_rotation(n1[m], n2[m]).residual)) * self.focal
        return sigma_e, sigma_r / 1.665

    def _restart_init(self, index, timestamp, ids, nrm, inliers, timings) -> OdometryResult:
        pose = self._last_pose.copy()
        self._add_frame(timestamp, pose, None)
        self._pending = []
        self._init_kf = self._new_keyframe(index, pose, ids[inliers], nrm[inliers])
        msg = "initializing: too few tracks left in the initialisation window; new first keyframe"
        return self._result(pose, inliers, True, "initializing", msg, timings)

    def _init_scale(self, timestamp: float, ref_timestamp: float) -> tuple[float, str]:
        """Length of the initial baseline: 1 for the first map; after a loss, the old speed."""
        if not self._reinit_note:
            return 1.0, ""
        dt = timestamp - ref_timestamp
        scale = self._scale_hint * dt if self._scale_hint is not None else np.nan
        if not np.isfinite(scale) or scale <= 0:
            return 1.0, "; new map scale NOT aligned to the previous one (no speed estimate)"
        return float(scale), "; scale aligned to the previous map by its last speed"

    def _resolve_window(
        self, poses: dict[int, np.ndarray], ids: np.ndarray, nrm: np.ndarray, inliers: np.ndarray
    ) -> dict[int, np.ndarray]:
        """Poses of the initialisation window's frames by PnP against the new landmarks.

        ``poses`` holds the two frames the map was built from (the current one is ``ids``,
        ``nrm``). Frames are visited newest first; one whose tracks have too few landmarks gets
        more, triangulated from the frames already posed (short tracks die before the map
        exists, so the map is extended backwards in time).
        """
        kf0 = self._keyframes[self._init_kf]
        views = {kf0.frame: (kf0.ids, kf0.normalized)}
        views.update({i: (a, b) for i, a, b in self._pending})
        cur = max(poses)
        views[cur] = (ids[inliers], nrm[inliers])
        known = {i: views[i] for i in poses}
        for j in sorted(views, reverse=True):
            if j in poses:
                continue
            vid, vnrm = views[j]
            ok, T, _ = self._pnp(vid, vnrm, self._frames[j].pose)
            if not ok:
                self._extend_map(vid, known, poses)
                ok, T, _ = self._pnp(vid, vnrm, self._frames[j].pose)
            if ok:
                poses[j] = T
                known[j] = views[j]
        return poses

    def _adjust_window(self, poses, ref_index, index, ids, nrm) -> dict[int, np.ndarray]:
        """Bundle adjustment of the window's posed frames and landmarks (fixes the two-view
        ambiguity of a small initial baseline); the reference stays, the first baseline keeps
        its length."""
        kf0 = self._keyframes[self._init_kf]
        views = {kf0.frame: (kf0.ids, kf0.normalized)}
        views.update({i: (a, b) for i, a, b in self._pending})
        views[index] = (ids, nrm)
        obs = []
        for f in poses:
            vid, vnrm = views[f]
            for tid, uv in zip(vid, vnrm, strict=True):
                if int(tid) in self._landmarks:
                    obs.append((f, int(tid), uv))
        poses, self._landmarks = bundle_adjust(
            poses,
            self._landmarks,
            obs,
            self.focal,
            fixed=ref_index,
            scale_pair=(ref_index, index),
            config=self.config.smoother,
        )
        return poses

    def _extend_map(self, ids: np.ndarray, known: dict, poses: dict[int, np.ndarray]) -> None:
        """Triangulate tracks in ``ids`` without a landmark from the posed frames that saw them."""
        cfg = self.config
        todo = {int(i) for i in ids if int(i) not in self._landmarks}
        if not todo or len(known) < 2:
            return
        near = min(known)  # the posed frame closest in time: shares most tracks
        ids_n, nrm_n = known[near]
        for far in sorted(known, reverse=True):  # widest baseline first
            if far == near or not todo:
                continue
            ids_f, nrm_f = known[far]
            ia, ib = _match(ids_n, ids_f)
            keep = np.array([int(i) in todo for i in ids_n[ia]], dtype=bool)
            ia, ib = ia[keep], ib[keep]
            if len(ia) == 0:
                continue
            tri = epipolar.triangulate(
                _inv(poses[near])[:3],
                _inv(poses[far])[:3],
                nrm_n[ia],
                nrm_f[ib],
                cfg.triangulation_max_error_px * self._k / self.focal,
                cfg.triangulation_parallax_deg,
            )
            for k in np.flatnonzero(tri.valid):
                tid = int(ids_n[ia[k]])
                self._landmarks[tid] = tri.points[k]
                todo.discard(tid)

    # ------------------------------------------------------------------ tracking
    def _pnp(self, ids, nrm, guess) -> tuple[bool, np.ndarray, np.ndarray]:
        """PnP against the landmarks; returns (ok, world_T_camera, inlier mask over ids)."""
        cfg = self.config
        has = np.array([int(i) in self._landmarks for i in ids], dtype=bool)
        mask = np.zeros(len(ids), bool)
        if has.sum() < max(cfg.min_pnp_points, 6):
            return False, guess, mask
        idx = np.flatnonzero(has)
        X = np.stack([self._landmarks[int(i)] for i in ids[idx]])
        x = nrm[idx] * self.focal
        try:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                X,
                x,
                self._Kn,
                None,
                iterationsCount=200,
                reprojectionError=cfg.pnp_threshold_px * self._k,
                confidence=0.999,
                flags=cv2.SOLVEPNP_EPNP,
            )
        except cv2.error:
            return False, guess, mask
        if not ok or inl is None or len(inl) < cfg.min_pnp_points:
            return False, guess, mask
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], x[inl], self._Kn, None, rvec, tvec)
        R = cv2.Rodrigues(rvec)[0]
        cTw = np.eye(4)
        cTw[:3, :3], cTw[:3, 3] = R, tvec.ravel()
        proj = X @ R.T + tvec.ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(proj[:, :2] / proj[:, 2:3] * self.focal - x, axis=1)
        good = (proj[:, 2] > 0) & (err < cfg.outlier_threshold_px * self._k)
        if good.sum() < cfg.min_pnp_points:
            return False, guess, mask
        self._last_pnp_median_px = float(np.median(err[good]))
        mask[idx[~good]] = False
        mask[idx[good]] = True
        return True, _inv(cTw), mask

    def _track(self, index, timestamp, ids, nrm, inliers, timings) -> OdometryResult:
        cfg = self.config
        kf = self._last_keyframe()
        tic = time.perf_counter()
        mapped = sum(int(i) in self._landmarks for i in ids[inliers])
        if mapped < cfg.refill_min_landmarks:
            self._refill_map()
        ok, pose, pnp_in = self._pnp(ids[inliers], nrm[inliers], self._last_pose)
        timings["pnp"] = 1e3 * (time.perf_counter() - tic)
        if ok:  # median of a 2-D Gaussian error norm is 1.177 sigma
            sigma = self._last_pnp_median_px / 1.177
            self._noise_px = 0.7 * self._noise_px + 0.3 * sigma
            depth = self._median_depth(pose, ids[inliers])
            self._scene_depth = depth if np.isfinite(depth) else self._scene_depth
        sel = np.flatnonzero(inliers)
        has = np.array([int(i) in self._landmarks for i in ids[sel]], dtype=bool)
        if ok:
            inliers[sel[has & ~pnp_in]] = False  # landmark reprojection outliers
        ia, ib = _match(kf.ids, ids)
        if ok:  # tracks without a landmark: epipolar check against their first view
            self._check_unmapped(pose, ids, nrm, inliers)
        ib_ok = inliers[ib]
        ia, ib = ia[ib_ok], ib[ib_ok]
        if len(ib) < cfg.min_tracks and not ok:
            what = f"{len(ib)} usable tracks"
            return self._lost(index, timestamp, ids, nrm, inliers, timings, what)
        n1, n2 = kf.normalized[ia], nrm[ib]
        flow = float(np.median(np.linalg.norm(n1 - n2, axis=1)) * self.focal) if len(ib) else 0.0
        rot = epipolar.fit_rotation(n1, n2) if len(ib) >= 3 else None
        rot_resid = float(np.median(rot.residual) * self.focal) if rot is not None else np.inf
        if len(ib) >= cfg.min_tracks and flow < cfg.stationary_flow_px:
            self._add_frame(timestamp, kf.pose, self._next_kf - 1)
            msg = f"stationary: median flow {flow:.2f} px vs keyframe"
            return self._result(kf.pose, inliers, False, "stationary", msg, timings)
        if ok:  # turning in place: the PnP centre stays within a tiny fraction of the depth
            rel_T = _inv(kf.pose) @ pose
            rotating = _angle_deg(rel_T[:3, :3]) > cfg.rotation_min_deg and np.linalg.norm(
                rel_T[:3, 3]
            ) < cfg.rotation_max_baseline * self._median_depth(pose, ids[inliers])
        else:
            rotating = (
                rot is not None
                and rot_resid < cfg.rotation_parallax_px
                and _angle_deg(rot.R) > cfg.rotation_min_deg
            )
        if not ok:
            fits = rot is not None and rot_resid < cfg.rotation_fallback_px
            if fits and len(ib) >= cfg.min_tracks:
                pose = kf.pose.copy()
                pose[:3, :3] = kf.pose[:3, :3] @ rot.R.T
                # coast only out of translation: after turning in place, the centre stays
                moving = self._state == "tracking" or self._coasting
                coast = cfg.fallback_velocity and moving
                centre = self._coasted_centre(timestamp) if coast else None
                if centre is None:
                    msg = "rotation only: too few landmarks, rotation about the keyframe centre"
                else:  # the refill can triangulate tracks seen from here on coasted poses
                    pose[:3, 3] = centre
                    self._remember_first_views(ids, nrm, inliers)
                    msg = "too few landmarks: rotation fitted, centre at the last velocity"
                msg += f" (rotation fit {rot_resid:.2f} px)"
                self._add_frame(timestamp, pose, self._next_kf - 1)
                is_kf = len(ib) < cfg.keyframe_track_ratio * len(kf.ids)
                if is_kf:
                    key = self._new_keyframe(index, pose, ids[inliers], nrm[inliers])
                    self._keyframes[key].moving = centre is not None
                    msg += "; keyframe"
                result = self._result(pose, inliers, is_kf, "rotation", msg, timings)
                self._coasting = centre is not None
                return result
            # the tracks may be fine: the map is gone (e.g. its landmarks left view in a pan)
            what = f"{int(has.sum())} of {len(ib)} tracks shared with the keyframe have a landmark"
            return self._lost(index, timestamp, ids, nrm, inliers, timings, what)
        state = "rotation" if rotating else "tracking"
        self._add_frame(timestamp, pose, self._next_kf - 1)
        self._recent.append((index, ids[inliers].copy(), nrm[inliers].copy()))
        # keyframe decision
        R_rel = pose[:3, :3].T @ kf.pose[:3, :3]  # camera_R_keyframe
        parallax = (
            float(np.rad2deg(np.median(epipolar.parallax_angles(R_rel, n1, n2))))
            if len(ib)
            else 0.0
        )
        kf_lms = np.array([int(i) in self._landmarks for i in kf.ids], dtype=bool)
        still = np.isin(kf.ids[kf_lms], ids[inliers]).mean() if kf_lms.any() else 0.0
        gap = index - kf.frame
        # while rotating only track loss makes a keyframe (its new tracks get no depth yet)
        make_kf = still < cfg.keyframe_track_ratio or (
            not rotating and (parallax >= cfg.keyframe_parallax_deg or gap >= cfg.keyframe_max_gap)
        )
        msg = f"{state}: {int(pnp_in.sum())} PnP inliers, parallax {parallax:.2f} deg"
        if not make_kf:
            return self._result(pose, inliers, False, state, msg, timings)
        key = self._new_keyframe(index, pose, ids[inliers], nrm[inliers])
        self._keyframes[key].moving = not rotating
        tic = time.perf_counter()
        new = self._triangulate_new(key)
        timings["triangulation"] = 1e3 * (time.perf_counter() - tic)
        tic = time.perf_counter()
        smsg = self._smooth(key, new)
        if self.config.relocalize_after_smoothing:
            self._relocalize_recent(index)
        self._recent = []
        timings["smoother"] = 1e3 * (time.perf_counter() - tic)
        live = set(ids[inliers].tolist())
        dead = [t for t in self._landmarks if t not in live]  # their tracks ended
        for t in dead:
            del self._landmarks[t]
        self._first_view = {t: v for t, v in self._first_view.items() if t in live}
        if self._smoother is not None:
            self._smoother.forget(dead)
        pose = self._keyframes[key].pose
        self._frames[index].pose = pose.copy()
        msg += f"; keyframe {key}, {len(new)} new landmarks{smsg}"
        return self._result(pose, inliers, True, state, msg, timings)

    def _check_unmapped(self, pose, ids, nrm, inliers) -> None:
        """Flag tracks without a landmark whose point left the epipolar line of its first view
        (the baseline since the track began, wider than frame to frame); remember first views
        of new tracks."""
        cfg = self.config
        first = self._first_view
        groups: dict[int, list[int]] = {}
        for j in np.flatnonzero(inliers):
            tid = int(ids[j])
            if tid not in self._landmarks and tid in first:
                groups.setdefault(first[tid][0], []).append(j)
        self._remember_first_views(ids, nrm, inliers)
        for frame, js in groups.items():
            rel = _inv(pose) @ self._frames[frame].pose  # camera_T_first
            if np.linalg.norm(rel[:3, 3]) == 0:
                continue
            E = epipolar.essential_from_pose(rel[:3, :3], rel[:3, 3])
            js = np.asarray(js)
            n1 = np.stack([first[int(ids[j])][1] for j in js])
            err = np.abs(epipolar.sampson_error(E, n1, nrm[js])) * self.focal
            inliers[js[err > 1.5 * cfg.epipolar_outlier_px * self._k]] = False

    def _remember_first_views(self, ids, nrm, inliers) -> None:
        """The frame about to be added is the first view of the unmapped tracks without one."""
        for j in np.flatnonzero(inliers):
            tid = int(ids[j])
            if tid not in self._landmarks and tid not in self._first_view:
                self._first_view[tid] = (len(self._frames), nrm[j].copy())

    def _refill_map(self) -> int:
        """Landmarks for the previous frame's tracks without one, triangulated between their
        first view and that frame (both posed); returns how many were made.

        In a fast pan the tracks can die before two keyframes see them, so keyframe
        triangulation alone leaves PnP without a map; these landmarks keep its scale.
        """
        if self._prev is None or not self._frames:
            return 0
        cfg = self.config
        ids_p, nrm_p = self._prev
        last = len(self._frames) - 1
        groups: dict[int, list[int]] = {}
        for j, tid in enumerate(ids_p.tolist()):
            view = self._first_view.get(tid)
            if tid not in self._landmarks and view is not None and view[0] < last:
                groups.setdefault(view[0], []).append(j)
        T_last = self._frame_pose(self._frames[last])
        made = 0
        for frame, js in groups.items():
            js = np.asarray(js)
            first = np.stack([self._first_view[int(ids_p[j])][1] for j in js])
            T_first = self._frame_pose(self._frames[frame])
            # a ray angle below the keyframe one only where the camera moved enough for it
            # at the scene's depth: turning in place, such angles are track noise
            baseline = float(np.linalg.norm(T_last[:3, 3] - T_first[:3, 3]))
            angle = min(cfg.refill_parallax_deg, cfg.triangulation_parallax_deg)
            if baseline < np.tan(np.deg2rad(angle)) * self._scene_depth:
                angle = cfg.triangulation_parallax_deg
            tri = epipolar.triangulate(
                _inv(T_first)[:3],
                _inv(T_last)[:3],
                first,
                nrm_p[js],
                cfg.triangulation_max_error_px * self._k / self.focal,
                angle,
            )
            for k in np.flatnonzero(tri.valid):
                self._landmarks[int(ids_p[js[k]])] = tri.points[k]
            made += int(tri.valid.sum())
        return made

    def _median_depth(self, pose: np.ndarray, ids: np.ndarray) -> float:
        """Median depth of this frame's landmarks in the camera ``pose`` (inf when none)."""
        pts = [self._landmarks[int(i)] for i in ids if int(i) in self._landmarks]
        if not pts:
            return np.inf
        cTw = _inv(pose)
        z = np.asarray(pts) @ cTw[2, :3] + cTw[2, 3]
        z = z[z > 0]
        return float(np.median(z)) if len(z) else np.inf

    def _relocalize_recent(self, index: int) -> None:
        """PnP the frames since the previous keyframe against the smoothed landmarks, so they
        agree with both smoothed keyframes around them (no jump at the new keyframe)."""
        for j, ids, nrm in self._recent:
            if j == index:
                continue
            f = self._frames[j]
            ok, pose, _ = self._pnp(ids, nrm, f.pose)
            if ok and f.ref is not None and f.ref in self._keyframes:
                f.pose = pose
                f.rel = _inv(self._keyframes[f.ref].pose) @ pose

    def _triangulate_new(self, key: int) -> list[int]:
        """Triangulate tracks of keyframe ``key`` without a landmark from their oldest view."""
        cfg = self.config
        kf = self._keyframes[key]
        todo = np.array([int(i) not in self._landmarks for i in kf.ids], dtype=bool)
        new: list[int] = []
        window = [k for k in sorted(self._keyframes) if k < key and len(self._keyframes[k].ids)]
        window = window[-cfg.smoother.lag_keyframes :]
        P2 = _inv(kf.pose)[:3]
        for k in window:
            if not todo.any():
                break
            old = self._keyframes[k]
            ia, ib = _match(old.ids, kf.ids)
            keep = todo[ib]
            ia, ib = ia[keep], ib[keep]
            if len(ib) == 0:
                continue
            tri = epipolar.triangulate(
                _inv(old.pose)[:3],
                P2,
                old.normalized[ia],
                kf.normalized[ib],
                cfg.triangulation_max_error_px * self._k / self.focal,
                cfg.triangulation_parallax_deg,
            )
            for j in np.flatnonzero(tri.valid):
                tid = int(kf.ids[ib[j]])
                self._landmarks[tid] = tri.points[j]
                new.append(tid)
                todo[ib[j]] = False
        return new

    # ------------------------------------------------------------------ smoothing
    def _start_smoother(self, keys: list[int]) -> str:
        """New smoother over keyframes ``keys`` (in time order): a prior on the first, the
        distance first-last fixed (scale), weak odometry between neighbours, and every landmark
        seen by two of them."""
        if not self.config.use_smoother:
            self._smoother = None
            return ""
        sm = self._smoother = KeyframeSmoother(self.focal, self.config.smoother)
        for n, k in enumerate(keys):
            pose = self._keyframes[k].pose
            if n == 0:
                sm.add_keyframe(k, pose, prior=True)
            elif n == len(keys) - 1:
                sm.add_keyframe(k, pose, scale_from=keys[0])
            else:
                sm.add_keyframe(k, pose, odometry_from=keys[n - 1])
        obs: dict[int, list] = {}
        for k in keys:
            kf = self._keyframes[k]
            for tid, uv in zip(kf.ids, kf.normalized, strict=True):
                if int(tid) in self._landmarks:
                    obs.setdefault(int(tid), []).append((k, uv))
        for tid, o in obs.items():
            sm.add_landmark(tid, self._landmarks[tid], o)
        return self._run_smoother()

    def _smooth(self, key: int, new: list[int]) -> str:
        sm = self._smoother
        if sm is None:
            if not self.config.use_smoother or key - 1 not in self._keyframes:
                return ""
            # (re)start anchored on the previous keyframe after a failed update
            msg = self._start_smoother([key - 1, key])
            return msg or "; smoother restarted from the last two keyframes"
        kf = self._keyframes[key]
        prev = key - 1
        sm.add_keyframe(key, kf.pose, odometry_from=prev if sm.has_keyframe(prev) else None)
        window = [k for k in sorted(self._keyframes) if k < key and sm.has_keyframe(k)]
        for tid, uv in zip(kf.ids, kf.normalized, strict=True):
            tid = int(tid)
            if sm.has_landmark(tid):
                sm.add_observation(key, tid, uv)
            elif tid in self._landmarks:  # new, or its last incarnation was marginalised
                obs = []
                for k in window:
                    old = self._keyframes[k]
                    hit = np.flatnonzero(old.ids == tid)
                    if len(hit):
                        obs.append((k, old.normalized[hit[0]]))
                obs.append((key, uv))
                sm.add_landmark(tid, self._landmarks[tid], obs)
        return self._run_smoother()

    def _run_smoother(self) -> str:
        sm = self._smoother
        try:
            sm.update()
        except RuntimeError as exc:
            self._smoother = None
            first = next(
                (ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__
            )
            return f"; smoother failed ({first[:80]}); restarting it at the next keyframe"
        for k, pose in sm.keyframe_poses().items():
            if k in self._keyframes:
                self._keyframes[k].pose = pose
        for tid, X in sm.landmarks().items():
            if tid in self._landmarks:
                self._landmarks[tid] = X
        return ""

    # ------------------------------------------------------------------ lost
    def _lost(self, index, timestamp, ids, nrm, inliers, timings, what: str) -> OdometryResult:
        pose = self._last_pose.copy()
        self._scale_hint = self._speed()
        self._landmarks = {}
        self._smoother = None
        self._initialized = False
        self._init_kf = None
        self._pending = []
        self._recent = []
        self._first_view = {}
        self._add_frame(timestamp, pose, None)
        self._reinit_note = "reinitialising after tracking loss"
        if inliers.sum() < self.config.min_tracks:  # blind: the first keyframe waits for tracks
            msg = f"tracking lost: {what}; reinitialising when tracks come back"
            return self._result(pose, inliers, False, "lost", msg, timings)
        self._init_kf = self._new_keyframe(index, pose, ids[inliers], nrm[inliers])
        msg = f"tracking lost: {what}; reinitialising from this frame"
        return self._result(pose, inliers, True, "lost", msg, timings)

    def _reset_after_error(
        self, index, next_kf, timestamp, ids, nrm, inliers, exc: Exception
    ) -> OdometryResult:
        """An internal inconsistency (a bug) hit frame ``index``: undo the frames and keyframes
        (keys from ``next_kf`` on) it added, drop the map and reinitialise from the last pose,
        as after a tracking loss."""
        del self._frames[index:]
        for key in [k for k in self._keyframes if k >= next_kf]:
            del self._keyframes[key]
        self._next_kf = next_kf
        for f in self._frames:  # no frame may refer to a dropped keyframe
            if f.keyframe is not None and f.keyframe not in self._keyframes:
                f.keyframe = None
            if f.ref is not None and f.ref not in self._keyframes:
                f.ref, f.rel = None, None
        what = f"{int(inliers.sum())} usable tracks"
        result = self._lost(index, timestamp, ids, nrm, inliers, {}, what)
        result.message = (
            f"internal error ({type(exc).__name__}: {exc}), odometry reset; {result.message}"
        )
        return result

    def _coasted_centre(self, timestamp: float, frames: int = 4) -> np.ndarray | None:
        """Camera centre at ``timestamp`` moving on at the mean velocity of the last
        ``frames`` steps, if that velocity is steady: within half its size of the mean over
        the ``frames`` steps before (a camera that stopped gives PnP noise, not a velocity).
        None otherwise, or with too few frames."""
        if len(self._frames) < 2 * frames + 1:
            return None
        picked = [self._frames[-1 - k * frames] for k in (2, 1, 0)]
        t = [f.timestamp for f in picked]
        c = [self._frame_pose(f)[:3, 3] for f in picked]
        if not (t[0] < t[1] < t[2]):
            return None
        v_before = (c[1] - c[0]) / (t[1] - t[0])
        v = (c[2] - c[1]) / (t[2] - t[1])
        if not np.linalg.norm(v - v_before) <= 0.5 * np.linalg.norm(v):
            return None
        return c[2] + v * (timestamp - t[2])

    def _speed(self) -> float | None:
        """Median map units per second of the last keyframe steps made while translating."""
        keys = sorted(self._keyframes)[-12:]
        speeds = []
        for k1, k2 in zip(keys[:-1], keys[1:], strict=True):
            a, b = self._keyframes[k1], self._keyframes[k2]
            dt = self._frames[b.frame].timestamp - self._frames[a.frame].timestamp
            if a.moving and b.moving and dt > 0:
                speeds.append(float(np.linalg.norm(b.pose[:3, 3] - a.pose[:3, 3])) / dt)
        speeds = speeds[-6:]
        return float(np.median(speeds)) if speeds and np.median(speeds) > 0 else None
