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
   both posed (at a lower ray angle where the camera moved enough for it at the scene's
   depth), so the map keeps its scale instead of being lost and re-initialised;
4. a keyframe is made on parallax, track loss or a frame gap; new landmarks are triangulated
   there from their oldest keyframe observation, the smoother (by default the bundle
   adjustment over the last keyframes of :mod:`geometry.window_ba`; a fixed-lag smoother,
   :mod:`geometry.smoother`, is the alternative) refines keyframe poses and landmarks, and the
   frames since the previous keyframe are re-localised against the smoothed landmarks;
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

The frames, keyframes and landmarks live in one :class:`~vo_front.odometry_base.MapState`;
step 2 is the :class:`~vo_front.odometry_init.Initializer`, which works on that same state.
"""

from __future__ import annotations

import time
from dataclasses import replace

import cv2
import numpy as np

from geometry import epipolar
from geometry.smoother import KeyframeSmoother, SmootherConfig, make_smoother
from geometry.so3 import rotation_angle, se3_inverse
from geometry.window_ba import WindowBundleAdjuster
from vo_front.odometry_base import (
    MapState,
    OdometryConfig,
    OdometryResult,
    View,
    match_ids,
)
from vo_front.odometry_init import Initializer

__all__ = ["Odometry", "OdometryConfig", "OdometryResult"]

# the final adjustment keeps a refitted focal length this many of its sigmas from the camera's
FOCAL_MIN_SIGMAS = 5.0


class Odometry:
    """Frame-by-frame monocular odometry; see the module docstring.

    ``map`` (:class:`~vo_front.odometry_base.MapState`) holds the frames, keyframes and
    landmarks; the initialiser works on the same instance until a map exists.
    """

    def __init__(
        self,
        camera,
        config: OdometryConfig | None = None,
        smoother: SmootherConfig | None = None,
    ):
        """``camera``: a :class:`geometry.camera.Camera` (its ``K`` gives the focal length);
        ``config`` / ``smoother``: the odometry's and the smoother's settings (None: defaults)."""
        self.camera = camera
        self.config = config or OdometryConfig()
        self.smoother_config = smoother or SmootherConfig()
        K = np.asarray(getattr(camera, "K", None), dtype=np.float64)
        if K.shape != (3, 3) or not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(
                "Odometry: camera must be a geometry.camera.Camera with a 3x3 K and positive "
                f"focal lengths, got {type(camera).__name__}"
            )
        self.focal = float(0.5 * (K[0, 0] + K[1, 1]))
        self._Kn = np.diag([self.focal, self.focal, 1.0])  # PnP on normalised * focal
        # keyframes far behind the smoother's window keep only their pose
        self.map = MapState(keep_observations=10 * (self.smoother_config.lag_keyframes + 2))
        self._initializer = Initializer(
            self.map,
            self.config,
            self.smoother_config,
            self.focal,
            pnp=self._pnp,
            start_smoother=self._start_smoother,
            relocalize=self._relocalize,
            threshold_factor=lambda: self._k,
        )
        self._state = "initializing"
        self._coasting = False  # the last frame's centre was extrapolated (fallback_velocity)
        self._scene_depth = np.inf  # median landmark depth at the last PnP pose
        self._recent: list[View] = []  # frames since the last keyframe
        self._noise_px = self.config.nominal_noise_px  # running estimate of the track noise
        self._prev: tuple[np.ndarray, np.ndarray] | None = None  # last frame's inlier ids, xy
        self._smoother: WindowBundleAdjuster | KeyframeSmoother | None = None
        self._last_pnp_median_px = np.nan  # median reprojection error (px) of the last PnP
        self.focal_refined: float | None = None  # px, when `finish` refitted the focal length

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
            ia, ib = match_ids(self._prev[0], ids)
            tic = time.perf_counter()
            if len(ia) >= epipolar.MIN_ESSENTIAL_POINTS:
                thr = self.config.ransac_threshold_px * self._k
                ess = epipolar.estimate_essential(self._prev[1][ia], nrm[ib], thr, self.focal)
                if ess.success:
                    err = epipolar.sampson_error(ess.E, self._prev[1][ia], nrm[ib])
                    bad = ~(np.abs(err) * self.focal < self.config.epipolar_outlier_px * self._k)
                    inliers[ib[bad]] = False
            timings["essential"] = 1e3 * (time.perf_counter() - tic)
        index, next_key = len(self.map.frames), self.map.next_key
        try:
            if not self.map.initialized:
                step = self._initializer.update(index, timestamp, ids, nrm, inliers.copy(), timings)
                result = self._result(*step, timings)
            else:
                result = self._track(index, timestamp, ids, nrm, inliers.copy(), timings)
        except (KeyError, IndexError) as exc:  # last line of defence: never crash on a frame
            result = self._reset_after_error(index, next_key, timestamp, ids, nrm, inliers, exc)
        self._prev = (ids[result.inliers], nrm[result.inliers])
        self.map.last_pose = result.pose
        timings["total"] = 1e3 * (time.perf_counter() - t0)
        result.timings_ms = timings
        return result

    def trajectory(self):
        """Best (smoothed) ``world_T_camera`` of every frame so far."""
        from geometry.trajectory import Trajectory

        frames = self.map.frames
        poses = (
            np.stack([self.map.frame_pose(f) for f in frames]) if frames else np.zeros((0, 4, 4))
        )
        stamps = np.array([f.timestamp for f in frames], dtype=np.float64)
        return Trajectory(stamps, poses)

    def finish(self) -> str:
        """Bundle-adjust the whole current map once, at the end of a run: every keyframe that
        keeps its observations and every landmark two of them saw, those of ended tracks
        included (the window only held the last ones), so that `trajectory` is the best
        estimate of the run. With ``SmootherConfig.final_refine_focal`` a second adjustment
        fits the focal length as well; its result replaces the first where the fitted focal
        length lies more than ``FOCAL_MIN_SIGMAS`` from the camera's (``focal_refined``).
        The poses given frame by frame are unchanged; returns a note."""
        cfg = self.smoother_config
        kfs = self.map.keyframes
        keys = [k for k in sorted(kfs) if k >= self.map.map_start and len(kfs[k].ids)]
        if cfg.final_iterations <= 0 or not self.map.initialized or len(keys) < 3:
            return ""
        tic = time.perf_counter()
        try:
            ba, used = self._adjust_map(keys, refine_focal=False)
        except RuntimeError as exc:
            return f"final bundle adjustment failed ({str(exc).strip()[:80]}); poses kept"
        self._keep_adjusted(ba)
        note = f"final bundle adjustment: {len(keys)} keyframes, {used} landmarks"
        if cfg.final_refine_focal:
            note += "; " + self._refine_focal(keys)
        ms = 1e3 * (time.perf_counter() - tic)
        return f"{note}, {ms:.0f} ms"

    def _adjust_map(self, keys: list[int], refine_focal: bool):
        """A bundle adjustment of keyframes ``keys`` and the landmarks two of them saw, run;
        returns it and the number of landmarks (RuntimeError when it fails)."""
        cfg = self.smoother_config
        whole = replace(
            cfg, lag_keyframes=len(keys), held_keyframes=0, iterations=cfg.final_iterations
        )
        ba = WindowBundleAdjuster(self.focal, whole, refine_focal=refine_focal)
        points = {**self.map.archive, **self.map.landmarks}
        seen: dict[int, list] = {}
        for k in keys:
            kf = self.map.keyframes[k]
            ba.add_keyframe(k, kf.pose)
            for tid, uv in zip(kf.ids.tolist(), kf.normalized, strict=True):
                if tid in points:
                    seen.setdefault(tid, []).append((k, uv))
        used = sum(ba.add_landmark(t, points[t], obs) for t, obs in seen.items())
        ba.update()
        return ba, used

    def _keep_adjusted(self, ba: WindowBundleAdjuster) -> None:
        for k, pose in ba.keyframe_poses().items():
            self.map.keyframes[k].pose = pose
        for tid, X in ba.landmarks().items():
            (self.map.landmarks if tid in self.map.landmarks else self.map.archive)[tid] = X

    def _refine_focal(self, keys: list[int]) -> str:
        """The map adjusted again with the focal length free, kept where the fit moved it
        clearly (``focal_refined``); returns a note."""
        try:
            ba, _ = self._adjust_map(keys, refine_focal=True)
        except RuntimeError as exc:
            return f"focal length not refined ({str(exc).strip()[:60]})"
        fit, sigma = ba.focal_estimate, ba.focal_sigma
        change = f"{self.focal:.1f} -> {fit:.1f} px ({100 * (fit / self.focal - 1):+.1f} %"
        sigmas = abs(fit - self.focal) / sigma if sigma > 0 else 0.0
        if not sigmas > FOCAL_MIN_SIGMAS:
            return f"focal length kept: the fit {change}, {sigmas:.1f} sigma) is within the noise"
        self._keep_adjusted(ba)
        self.focal_refined = fit
        return f"focal length refined {change}, {sigmas:.0f} sigma)"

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

    def _result(self, pose, inliers, is_kf, state, message, timings) -> OdometryResult:
        self._state = state
        self._coasting = False  # set again by a coasting fallback after this
        lids = np.fromiter(self.map.landmarks.keys(), dtype=np.int64, count=len(self.map.landmarks))
        pts = np.stack([self.map.landmarks[i] for i in lids]) if len(lids) else np.zeros((0, 3))
        return OdometryResult(
            pose.copy(), inliers, is_kf, state, lids, pts, int(inliers.sum()), message, timings
        )

    # ------------------------------------------------------------------ tracking
    def _pnp(self, ids, nrm, guess) -> tuple[bool, np.ndarray, np.ndarray]:
        """PnP against the landmarks; returns (ok, world_T_camera, inlier mask over ids)."""
        cfg = self.config
        has = np.array([int(i) in self.map.landmarks for i in ids], dtype=bool)
        mask = np.zeros(len(ids), bool)
        if has.sum() < max(cfg.min_pnp_points, 6):
            return False, guess, mask
        idx = np.flatnonzero(has)
        X = np.stack([self.map.landmarks[int(i)] for i in ids[idx]])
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
        return True, se3_inverse(cTw), mask

    def _track(self, index, timestamp, ids, nrm, inliers, timings) -> OdometryResult:
        cfg = self.config
        kf = self.map.last_keyframe()
        tic = time.perf_counter()
        mapped = sum(int(i) in self.map.landmarks for i in ids[inliers])
        if mapped < cfg.refill_min_landmarks:
            self._refill_map()
        ok, pose, pnp_in = self._pnp(ids[inliers], nrm[inliers], self.map.last_pose)
        timings["pnp"] = 1e3 * (time.perf_counter() - tic)
        if ok:  # median of a 2-D Gaussian error norm is 1.177 sigma
            sigma = self._last_pnp_median_px / 1.177
            self._noise_px = 0.7 * self._noise_px + 0.3 * sigma
            depth = self._median_depth(pose, ids[inliers])
            self._scene_depth = depth if np.isfinite(depth) else self._scene_depth
        sel = np.flatnonzero(inliers)
        has = np.array([int(i) in self.map.landmarks for i in ids[sel]], dtype=bool)
        if ok:
            inliers[sel[has & ~pnp_in]] = False  # landmark reprojection outliers
        ia, ib = match_ids(kf.ids, ids)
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
            self.map.add_frame(timestamp, kf.pose, self.map.next_key - 1)
            msg = f"stationary: median flow {flow:.2f} px vs keyframe"
            return self._result(kf.pose, inliers, False, "stationary", msg, timings)
        if ok:  # turning in place: the PnP centre stays within a tiny fraction of the depth
            rel_T = se3_inverse(kf.pose) @ pose
            turned = np.degrees(rotation_angle(rel_T[:3, :3])) > cfg.rotation_min_deg
            moved = np.linalg.norm(rel_T[:3, 3])
            rotating = turned and (
                moved < cfg.rotation_max_baseline * self._median_depth(pose, ids[inliers])
            )
        else:
            rotating = (
                rot is not None
                and rot_resid < cfg.rotation_parallax_px
                and np.degrees(rotation_angle(rot.R)) > cfg.rotation_min_deg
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
                    self.map.remember_first_views(ids, nrm, inliers)
                    msg = "too few landmarks: rotation fitted, centre at the last velocity"
                msg += f" (rotation fit {rot_resid:.2f} px)"
                self.map.add_frame(timestamp, pose, self.map.next_key - 1)
                is_kf = len(ib) < cfg.keyframe_track_ratio * len(kf.ids)
                if is_kf:
                    key = self.map.new_keyframe(index, pose, ids[inliers], nrm[inliers])
                    self.map.keyframes[key].moving = centre is not None
                    msg += "; keyframe"
                result = self._result(pose, inliers, is_kf, "rotation", msg, timings)
                self._coasting = centre is not None
                return result
            # the tracks may be fine: the map is gone (e.g. its landmarks left view in a pan)
            what = f"{int(has.sum())} of {len(ib)} tracks shared with the keyframe have a landmark"
            return self._lost(index, timestamp, ids, nrm, inliers, timings, what)
        state = "rotation" if rotating else "tracking"
        self.map.add_frame(timestamp, pose, self.map.next_key - 1)
        self._recent.append((index, ids[inliers].copy(), nrm[inliers].copy()))
        # keyframe decision
        R_rel = pose[:3, :3].T @ kf.pose[:3, :3]  # camera_R_keyframe
        parallax = (
            float(np.rad2deg(np.median(epipolar.parallax_angles(R_rel, n1, n2))))
            if len(ib)
            else 0.0
        )
        kf_lms = np.array([int(i) in self.map.landmarks for i in kf.ids], dtype=bool)
        still = np.isin(kf.ids[kf_lms], ids[inliers]).mean() if kf_lms.any() else 0.0
        gap = index - kf.frame
        # while rotating only track loss makes a keyframe (its new tracks get no depth yet)
        make_kf = still < cfg.keyframe_track_ratio or (
            not rotating and (parallax >= cfg.keyframe_parallax_deg or gap >= cfg.keyframe_max_gap)
        )
        msg = f"{state}: {int(pnp_in.sum())} PnP inliers, parallax {parallax:.2f} deg"
        if not make_kf:
            return self._result(pose, inliers, False, state, msg, timings)
        key = self.map.new_keyframe(index, pose, ids[inliers], nrm[inliers])
        self.map.keyframes[key].moving = not rotating
        tic = time.perf_counter()
        new = self._triangulate_new(key)
        timings["triangulation"] = 1e3 * (time.perf_counter() - tic)
        tic = time.perf_counter()
        smsg = self._smooth(key, new)
        if self.config.relocalize_after_smoothing:
            self._relocalize(self._recent, index)
        self._recent = []
        timings["smoother"] = 1e3 * (time.perf_counter() - tic)
        live = set(ids[inliers].tolist())
        dead = [t for t in self.map.landmarks if t not in live]  # their tracks ended
        for t in dead:
            self.map.archive[t] = self.map.landmarks.pop(t)
        self.map.first_view = {t: v for t, v in self.map.first_view.items() if t in live}
        if self._smoother is not None:
            self._smoother.forget(dead)
        pose = self.map.keyframes[key].pose
        self.map.frames[index].pose = pose.copy()
        msg += f"; keyframe {key}, {len(new)} new landmarks{smsg}"
        return self._result(pose, inliers, True, state, msg, timings)

    def _check_unmapped(self, pose, ids, nrm, inliers) -> None:
        """Flag tracks without a landmark whose point left the epipolar line of its first view
        (the baseline since the track began, wider than frame to frame); remember first views
        of new tracks."""
        first = self.map.first_view
        groups: dict[int, list[int]] = {}  # first-view frame -> rows
        for j in np.flatnonzero(inliers):
            tid = int(ids[j])
            if tid not in self.map.landmarks and tid in first:
                groups.setdefault(first[tid][0], []).append(j)
        self.map.remember_first_views(ids, nrm, inliers)
        limit = 1.5 * self.config.epipolar_outlier_px * self._k  # wider baseline, wider limit
        for frame, js in groups.items():
            rel = se3_inverse(pose) @ self.map.frames[frame].pose  # camera_T_first
            if np.linalg.norm(rel[:3, 3]) == 0:  # no baseline (first seen here): no evidence
                continue
            js = np.asarray(js)
            E = epipolar.essential_from_pose(rel[:3, :3], rel[:3, 3])
            n1 = np.stack([first[int(ids[j])][1] for j in js])
            err = np.abs(epipolar.sampson_error(E, n1, nrm[js])) * self.focal
            inliers[js[err > limit]] = False

    def _refill_map(self) -> int:
        """Landmarks for the previous frame's tracks without one, triangulated between their
        first view and that frame (both posed); returns how many were made.

        In a fast pan the tracks can die before two keyframes see them, so keyframe
        triangulation alone leaves PnP without a map; these landmarks keep its scale.
        """
        if self._prev is None or not self.map.frames:
            return 0
        cfg = self.config
        ids_p, nrm_p = self._prev
        last = len(self.map.frames) - 1
        groups: dict[int, list[int]] = {}
        for j, tid in enumerate(ids_p.tolist()):
            view = self.map.first_view.get(tid)
            if tid not in self.map.landmarks and view is not None and view[0] < last:
                groups.setdefault(view[0], []).append(j)
        T_last = self.map.frame_pose(self.map.frames[last])
        made = 0
        for frame, js in groups.items():
            js = np.asarray(js)
            first = np.stack([self.map.first_view[int(ids_p[j])][1] for j in js])
            T_first = self.map.frame_pose(self.map.frames[frame])
            # a ray angle below the keyframe one only where the camera moved enough for it
            # at the scene's depth: turning in place, such angles are track noise
            baseline = float(np.linalg.norm(T_last[:3, 3] - T_first[:3, 3]))
            angle = min(cfg.refill_parallax_deg, cfg.triangulation_parallax_deg)
            if baseline < np.tan(np.deg2rad(angle)) * self._scene_depth:
                angle = cfg.triangulation_parallax_deg
            tri = epipolar.triangulate(
                se3_inverse(T_first)[:3],
                se3_inverse(T_last)[:3],
                first,
                nrm_p[js],
                cfg.triangulation_max_error_px * self._k / self.focal,
                angle,
            )
            for k in np.flatnonzero(tri.valid):
                self.map.landmarks[int(ids_p[js[k]])] = tri.points[k]
            made += int(tri.valid.sum())
        return made

    def _median_depth(self, pose: np.ndarray, ids: np.ndarray) -> float:
        """Median depth of this frame's landmarks in the camera ``pose`` (inf when none)."""
        pts = [self.map.landmarks[int(i)] for i in ids if int(i) in self.map.landmarks]
        if not pts:
            return np.inf
        cTw = se3_inverse(pose)
        z = np.asarray(pts) @ cTw[2, :3] + cTw[2, 3]
        z = z[z > 0]
        return float(np.median(z)) if len(z) else np.inf

    def _relocalize(self, views: list[View], index: int) -> None:
        """PnP the frames ``views`` (those since the previous keyframe; frame ``index``
        excepted) against the smoothed landmarks, so they agree with both smoothed keyframes
        around them (no jump at the new keyframe)."""
        for j, ids, nrm in views:
            if j == index:
                continue
            f = self.map.frames[j]
            ok, pose, _ = self._pnp(ids, nrm, f.pose)
            if ok and f.ref is not None and f.ref in self.map.keyframes:
                f.pose = pose
                f.rel = se3_inverse(self.map.keyframes[f.ref].pose) @ pose

    def _triangulate_new(self, key: int) -> list[int]:
        """Triangulate tracks of keyframe ``key`` without a landmark from their oldest view."""
        cfg = self.config
        kf = self.map.keyframes[key]
        todo = np.array([int(i) not in self.map.landmarks for i in kf.ids], dtype=bool)
        new: list[int] = []
        window = [
            k for k in sorted(self.map.keyframes) if k < key and len(self.map.keyframes[k].ids)
        ]
        window = window[-self.smoother_config.lag_keyframes :]
        P2 = se3_inverse(kf.pose)[:3]
        for k in window:
            if not todo.any():
                break
            old = self.map.keyframes[k]
            ia, ib = match_ids(old.ids, kf.ids)
            keep = todo[ib]
            ia, ib = ia[keep], ib[keep]
            if len(ib) == 0:
                continue
            tri = epipolar.triangulate(
                se3_inverse(old.pose)[:3],
                P2,
                old.normalized[ia],
                kf.normalized[ib],
                cfg.triangulation_max_error_px * self._k / self.focal,
                cfg.triangulation_parallax_deg,
            )
            for j in np.flatnonzero(tri.valid):
                tid = int(kf.ids[ib[j]])
                self.map.landmarks[tid] = tri.points[j]
                new.append(tid)
                todo[ib[j]] = False
        return new

    # ------------------------------------------------------------------ smoothing
    def _start_smoother(self, keys: list[int]) -> str:
        """New smoother over keyframes ``keys`` (in time order): a prior on the first, the
        distance first-last fixed (scale), weak odometry between neighbours, and every landmark
        seen by two of them."""
        sm = self._smoother = make_smoother(self.focal, self.smoother_config)
        for n, k in enumerate(keys):
            pose = self.map.keyframes[k].pose
            if n == 0:
                sm.add_keyframe(k, pose, prior=True)
            elif n == len(keys) - 1:
                sm.add_keyframe(k, pose, scale_from=keys[0])
            else:
                sm.add_keyframe(k, pose, odometry_from=keys[n - 1])
        obs: dict[int, list] = {}
        for k in keys:
            kf = self.map.keyframes[k]
            for tid, uv in zip(kf.ids, kf.normalized, strict=True):
                if int(tid) in self.map.landmarks:
                    obs.setdefault(int(tid), []).append((k, uv))
        for tid, o in obs.items():
            sm.add_landmark(tid, self.map.landmarks[tid], o)
        return self._run_smoother()

    def _smooth(self, key: int, new: list[int]) -> str:
        sm = self._smoother
        if sm is None:
            if key - 1 not in self.map.keyframes:
                return ""
            # (re)start anchored on the previous keyframe after a failed update
            msg = self._start_smoother([key - 1, key])
            return msg or "; smoother restarted from the last two keyframes"
        kf = self.map.keyframes[key]
        prev = key - 1
        sm.add_keyframe(key, kf.pose, odometry_from=prev if sm.has_keyframe(prev) else None)
        window = [k for k in sorted(self.map.keyframes) if k < key and sm.has_keyframe(k)]
        for tid, uv in zip(kf.ids, kf.normalized, strict=True):
            tid = int(tid)
            if sm.has_landmark(tid):
                sm.add_observation(key, tid, uv)
            elif tid in self.map.landmarks:  # new, or its last incarnation was marginalised
                obs = []
                for k in window:
                    old = self.map.keyframes[k]
                    hit = np.flatnonzero(old.ids == tid)
                    if len(hit):
                        obs.append((k, old.normalized[hit[0]]))
                obs.append((key, uv))
                sm.add_landmark(tid, self.map.landmarks[tid], obs)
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
            if k in self.map.keyframes:
                self.map.keyframes[k].pose = pose
        for tid, X in sm.landmarks().items():
            if tid in self.map.landmarks:
                self.map.landmarks[tid] = X
            elif tid in self.map.archive:
                self.map.archive[tid] = X
        return ""

    # ------------------------------------------------------------------ lost
    def _lost(self, index, timestamp, ids, nrm, inliers, timings, what: str) -> OdometryResult:
        pose = self.map.last_pose.copy()
        self.map.scale_hint = self._speed()
        self.map.forget_map()
        self._smoother = None
        self._recent = []
        self.map.add_frame(timestamp, pose, None)
        self.map.reinit_note = "reinitialising after tracking loss"
        if inliers.sum() < self.config.min_tracks:  # blind: the first keyframe waits for tracks
            msg = f"tracking lost: {what}; reinitialising when tracks come back"
            return self._result(pose, inliers, False, "lost", msg, timings)
        self.map.init_key = self.map.new_keyframe(index, pose, ids[inliers], nrm[inliers])
        msg = f"tracking lost: {what}; reinitialising from this frame"
        return self._result(pose, inliers, True, "lost", msg, timings)

    def _reset_after_error(
        self, index, next_key, timestamp, ids, nrm, inliers, exc: Exception
    ) -> OdometryResult:
        """An internal inconsistency (a bug) hit frame ``index``: undo the frames and keyframes
        (keys from ``next_key`` on) it added, drop the map and reinitialise from the last pose,
        as after a tracking loss."""
        del self.map.frames[index:]
        for key in [k for k in self.map.keyframes if k >= next_key]:
            del self.map.keyframes[key]
        self.map.next_key = next_key
        for f in self.map.frames:  # no frame may refer to a dropped keyframe
            if f.keyframe is not None and f.keyframe not in self.map.keyframes:
                f.keyframe = None
            if f.ref is not None and f.ref not in self.map.keyframes:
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
        if len(self.map.frames) < 2 * frames + 1:
            return None
        picked = [self.map.frames[-1 - k * frames] for k in (2, 1, 0)]
        t = [f.timestamp for f in picked]
        c = [self.map.frame_pose(f)[:3, 3] for f in picked]
        if not (t[0] < t[1] < t[2]):
            return None
        v_before = (c[1] - c[0]) / (t[1] - t[0])
        v = (c[2] - c[1]) / (t[2] - t[1])
        if not np.linalg.norm(v - v_before) <= 0.5 * np.linalg.norm(v):
            return None
        return c[2] + v * (timestamp - t[2])

    def _speed(self) -> float | None:
        """Median map units per second of the last keyframe steps made while translating."""
        keys = sorted(self.map.keyframes)[-12:]
        speeds = []
        for k1, k2 in zip(keys[:-1], keys[1:], strict=True):
            a, b = self.map.keyframes[k1], self.map.keyframes[k2]
            dt = self.map.frames[b.frame].timestamp - self.map.frames[a.frame].timestamp
            if a.moving and b.moving and dt > 0:
                speeds.append(float(np.linalg.norm(b.pose[:3, 3] - a.pose[:3, 3])) / dt)
        speeds = speeds[-6:]
        return float(np.median(speeds)) if speeds and np.median(speeds) > 0 else None
