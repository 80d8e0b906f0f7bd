"""Sliding-window bundle adjustment over keyframes: the odometry's default smoother.

After every keyframe, Levenberg-Marquardt solves a full bundle adjustment of the newest
``lag_keyframes`` keyframes and every landmark they observe, from the current estimate until
it converges. The oldest two keyframes of the window are held
(gauge and scale: their poses were solved while they were free), and so are the
``held_keyframes`` before the window, whose observations of the window's landmarks still
count (a long track keeps its long baseline). What leaves is fixed, not marginalised, as in
the local bundle adjustment of keyframe SLAM systems. A landmark whose track ended keeps
its observations while a kept keyframe sees it.

Why not a fixed-lag smoother (:mod:`geometry.smoother`): that linearises each landmark once,
when it is marginalised, and runs a few iterations per keyframe, so an early error in the
scale stays locked in; a bundle adjustment of the same keyframes can still correct it.

Same interface as :class:`geometry.smoother.KeyframeSmoother`; use
:func:`geometry.smoother.make_smoother` to get the one ``SmootherConfig.backend`` names.
"""

from __future__ import annotations

import contextlib

import gtsam
import numpy as np

from geometry.native_output import silenced
from geometry.smoother_config import SmootherConfig, landmark_key, pixel_noise, pose_key

__all__ = ["WindowBundleAdjuster"]

FIXED_KEYFRAMES = 2  # oldest keyframes of the window held: gauge (6 DOF) and scale
MIN_KEYFRAME_LANDMARKS = 6  # a free keyframe observing fewer is held (it would be singular)
HOLD_SIGMA = 1e-6  # prior on a held keyframe (rad, map units)
# prior on each landmark, sigma = this x its distance to the first camera seeing it: it only
# keeps a landmark behind a camera determinate (the fixed-lag smoother's 1x pulls landmarks
# back to their triangulation)
LANDMARK_PRIOR_SCALE = 100.0
FOCAL_PRIOR = 0.1  # with refine_focal: prior sigma of the focal length, x the nominal one
CALIBRATION_KEY = gtsam.symbol("c", 0)


class WindowBundleAdjuster:
    """Queue keyframes, landmarks and observations, then :meth:`update` once per keyframe."""

    def __init__(
        self, focal: float, config: SmootherConfig | None = None, refine_focal: bool = False
    ):
        """``focal``: the nominal focal length (px) the normalised observations are scaled
        by; ``refine_focal``: the focal length is a variable too (one for every keyframe;
        after `update`, ``focal_estimate`` and its marginal ``focal_sigma``, both px)."""
        if not focal > 0:
            raise ValueError(f"focal must be > 0 (pixels), got {focal}")
        self.config = cfg = config or SmootherConfig()
        if cfg.lag_keyframes < FIXED_KEYFRAMES + 1:
            raise ValueError(f"lag_keyframes must be >= 3, got {cfg.lag_keyframes}")
        self.focal = float(focal)
        self._K = gtsam.Cal3_S2(self.focal, self.focal, 0.0, 0.0, 0.0)
        self._pix_noise = pixel_noise(cfg)
        self._order: list[int] = []  # held keyframes, then those of the window, oldest first
        self._poses: dict[int, np.ndarray] = {}
        self._obs: dict[int, dict[int, np.ndarray]] = {}  # keyframe -> landmark -> normalised xy
        self._points: dict[int, np.ndarray] = {}
        self._prior_sigma: dict[int, float] = {}  # landmark -> weak prior sigma (map units)
        self.refine_focal = bool(refine_focal)
        self.focal_estimate = self.focal
        self.focal_sigma = float("nan")

    # ------------------------------------------------------------------ queries
    def has_keyframe(self, key: int) -> bool:
        return key in self._poses

    def has_landmark(self, lid: int) -> bool:
        return lid in self._points

    def forget(self, lids) -> None:
        """Tracks that ended: their landmarks keep the observations the window holds (they
        still tie its keyframes together) and leave with the last keyframe seeing them."""

    def pose(self, key: int) -> np.ndarray | None:
        return self._poses.get(key)

    def stats(self) -> dict[str, int]:
        """Sizes of the window (bounded by the lag and the landmarks it sees)."""
        return {
            "keyframes": len(self._window()),
            "landmarks": len(self._points),
            "bookkeeping": sum(len(o) for o in self._obs.values()),
        }

    def keyframe_poses(self) -> dict[int, np.ndarray]:
        """Poses of the window's keyframes (not of the held ones before it)."""
        return {k: self._poses[k].copy() for k in self._window()}

    def _window(self) -> list[int]:
        return self._order[-self.config.lag_keyframes :]

    def landmarks(self) -> dict[int, np.ndarray]:
        return {i: X.copy() for i, X in self._points.items()}

    # ------------------------------------------------------------------ building
    def add_keyframe(
        self,
        key: int,
        pose: np.ndarray,
        prior: bool = False,
        scale_from: int | None = None,
        odometry_from: int | None = None,
    ) -> None:
        """Add keyframe ``key`` with initial ``world_T_camera`` ``pose``; the oldest keyframe
        leaves the window when it is full.

        ``prior``, ``scale_from`` and ``odometry_from`` are accepted for the fixed-lag
        smoother's interface: here the gauge and the scale are always the two oldest keyframes
        of the window (the first two keyframes of a new window), and a keyframe is tied to its
        neighbours by the landmarks they share.
        """
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"pose must have shape (4, 4), got {pose.shape}")
        if key in self._poses:
            raise ValueError(f"keyframe {key} was already added")
        for ref in (scale_from, odometry_from):
            if ref is not None and ref not in self._poses:
                raise ValueError(f"reference keyframe {ref} is not in the window")
        self._order.append(key)
        self._poses[key] = pose.copy()
        self._obs[key] = {}
        while len(self._order) > self.config.lag_keyframes + self.config.held_keyframes:
            old = self._order.pop(0)
            del self._poses[old], self._obs[old]

    def add_landmark(
        self, lid: int, point: np.ndarray, observations: list[tuple[int, np.ndarray]]
    ) -> bool:
        """Add landmark ``lid`` at world ``point`` with its ``(keyframe, normalised xy)``.

        Needs two observations by kept keyframes (the window and the held ones before it);
        returns False (nothing added) otherwise or when the landmark exists already.
        """
        if lid in self._points:
            return False
        obs = [(k, uv) for k, uv in observations if k in self._poses]
        point = np.asarray(point, np.float64).reshape(3)
        if len({k for k, _ in obs}) < 2 or not np.all(np.isfinite(point)):
            return False
        self._points[lid] = point.copy()
        first = self._poses[obs[0][0]]
        dist = float(np.linalg.norm(point - first[:3, 3]))
        self._prior_sigma[lid] = max(LANDMARK_PRIOR_SCALE * dist, 1e-3)
        for k, uv in obs:
            self._obs[k][lid] = np.asarray(uv, np.float64).reshape(2).copy()
        return True

    def add_observation(self, key: int, lid: int, uv: np.ndarray) -> bool:
        """Add an observation (normalised xy) of an existing landmark by keyframe ``key``."""
        if lid not in self._points or key not in self._poses:
            return False
        self._obs[key][lid] = np.asarray(uv, np.float64).reshape(2).copy()
        return True

    # ------------------------------------------------------------------ solving
    def update(self) -> None:
        """Bundle-adjust the window (Levenberg-Marquardt until converged, at most
        ``config.iterations`` iterations). Raises ``RuntimeError`` (gtsam's exceptions) when
        the system is degenerate; the estimate is then left as it was."""
        cfg = self.config
        window = self._window()
        held = len(self._order) - len(window) + FIXED_KEYFRAMES  # held: the first ones
        count: dict[int, int] = {}
        for k in self._order:
            for lid in self._obs[k]:
                count[lid] = count.get(lid, 0) + 1
        free = set().union(*(self._obs[k].keys() for k in self._order[held:]))
        used = [lid for lid, c in count.items() if c >= 2 and lid in free]
        if len(window) < 2 or not used:
            return
        use = set(used)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        hold = gtsam.noiseModel.Isotropic.Sigma(6, HOLD_SIGMA)
        for n, k in enumerate(self._order):
            seen = sum(lid in use for lid in self._obs[k])
            if n < held and not seen:
                continue
            P = gtsam.Pose3(self._poses[k])
            values.insert(pose_key(k), P)
            if n < held or seen < MIN_KEYFRAME_LANDMARKS:
                graph.add(gtsam.PriorFactorPose3(pose_key(k), P, hold))
            for lid, uv in self._obs[k].items():
                if lid in use:
                    graph.add(self._projection(uv * self.focal, k, lid))
        for lid in used:
            X = gtsam.Point3(self._points[lid])
            values.insert(landmark_key(lid), X)
            noise = gtsam.noiseModel.Isotropic.Sigma(3, self._prior_sigma[lid])
            graph.add(gtsam.PriorFactorPoint3(landmark_key(lid), X, noise))
        if self.refine_focal:
            calibration = gtsam.Cal3Bundler(self.focal_estimate, 0.0, 0.0, 0.0, 0.0)
            values.insert(CALIBRATION_KEY, calibration)
            sigmas = np.array([FOCAL_PRIOR * self.focal, 1e-6, 1e-6])  # no radial distortion
            noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
            graph.add(gtsam.PriorFactorCal3Bundler(CALIBRATION_KEY, calibration, noise))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(cfg.iterations)
        params.setRelativeErrorTol(1e-4)
        # the calibrated factor prints each cheirality exception (a landmark behind a camera
        # in a trial step) to the C++ stdout
        quiet = silenced(1) if self.refine_focal else contextlib.nullcontext()
        with quiet:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
            if self.refine_focal:
                self.focal_estimate = float(result.atCal3Bundler(CALIBRATION_KEY).fx())
                cov = gtsam.Marginals(graph, result).marginalCovariance(CALIBRATION_KEY)
                self.focal_sigma = float(np.sqrt(cov[0, 0]))
        # landmarks no kept keyframe sees any more leave (the new keyframe's observations
        # are in by now)
        for lid in [i for i in self._points if i not in count]:
            del self._points[lid], self._prior_sigma[lid]
        for k in self._order[held:]:
            self._poses[k] = result.atPose3(pose_key(k)).matrix()
        for lid in used:
            self._points[lid] = np.asarray(result.atPoint3(landmark_key(lid)))

    def _projection(self, measured: np.ndarray, key: int, lid: int):
        """Reprojection factor of landmark ``lid`` in keyframe ``key`` (``measured`` in px at
        the nominal focal length), with the focal length a variable under ``refine_focal``."""
        if self.refine_focal:
            return gtsam.GeneralSFMFactor2Cal3Bundler(
                measured, self._pix_noise, pose_key(key), landmark_key(lid), CALIBRATION_KEY
            )
        return gtsam.GenericProjectionFactorCal3_S2(
            measured, self._pix_noise, pose_key(key), landmark_key(lid), self._K
        )
