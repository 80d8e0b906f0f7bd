"""A gtsam fixed-lag smoother over keyframe poses and the landmarks they observe (the
alternative to the default sliding-window bundle adjustment of :mod:`geometry.window_ba`),
:func:`make_smoother`, which builds the one the settings name, and :func:`bundle_adjust`.
The settings, :class:`SmootherConfig`, live in :mod:`geometry.smoother_config`.

Variables are keyframe poses ``x<k>`` (``world_T_camera``) and landmarks ``l<id>`` (world
points); each observation is a ``GenericProjectionFactorCal3_S2`` with a robust (Huber or
Cauchy) pixel noise. The first keyframe gets a tight prior (gauge) and the second a range
factor to the first (scale), so the whole window keeps the scale of the first baseline; older
keyframes and the landmarks seen only by them are marginalised by
``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt), which keeps memory bounded.

Keyframe keys double as the smoother's timestamps (the lag is counted in keyframes). A factor
touching a marginalised key would raise ``IndeterminantLinearSystemException``: observations of
landmarks that are gone are ignored (see :meth:`KeyframeSmoother.has_landmark`).
"""

from __future__ import annotations

import gtsam
import numpy as np

from geometry.smoother_config import SmootherConfig, landmark_key, pixel_noise, pose_key
from geometry.window_ba import WindowBundleAdjuster

__all__ = ["KeyframeSmoother", "SmootherConfig", "bundle_adjust", "make_smoother"]


def make_smoother(focal: float, config: SmootherConfig | None = None):
    """The smoother ``config.backend`` names: a :class:`geometry.window_ba.WindowBundleAdjuster`
    for ``"window"``, else a :class:`KeyframeSmoother`; both have the same interface."""
    config = config or SmootherConfig()
    if config.backend == "window":
        return WindowBundleAdjuster(focal, config)
    return KeyframeSmoother(focal, config)


class KeyframeSmoother:
    """Queue keyframes, landmarks and observations, then :meth:`update` once per keyframe."""

    def __init__(self, focal: float, config: SmootherConfig | None = None):
        if not focal > 0:
            raise ValueError(f"focal must be > 0 (pixels), got {focal}")
        self.config = cfg = config or SmootherConfig(backend="batch")
        if cfg.lag_keyframes < 2:
            raise ValueError(f"lag_keyframes must be >= 2, got {cfg.lag_keyframes}")
        self.focal = float(focal)
        self._K = gtsam.Cal3_S2(self.focal, self.focal, 0.0, 0.0, 0.0)
        if cfg.backend == "batch":
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(cfg.iterations)
            self._smoother = gtsam.BatchFixedLagSmoother(cfg.lag_keyframes - 0.5, params)
        elif cfg.backend == "isam2":
            params = gtsam.ISAM2Params()
            params.setRelinearizeThreshold(0.01)
            params.relinearizeSkip = 1
            self._smoother = gtsam.IncrementalFixedLagSmoother(cfg.lag_keyframes - 0.5, params)
        else:
            raise ValueError(
                f"KeyframeSmoother backend must be 'batch' or 'isam2', got {cfg.backend!r} "
                "(make_smoother builds the 'window' one)"
            )
        self._pix_noise = pixel_noise(cfg)
        self._graph = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        self._stamps: dict[int, float] = {}
        self._estimate = gtsam.Values()
        self._kf_live: set[int] = set()
        self._lm_live: set[int] = set()
        self._lm_ever: set[int] = set()
        self._lm_sym: dict[int, int] = {}  # landmark id -> current symbol index (re-added ids)
        self._lm_count = 0
        self._lm_last_obs: dict[int, int] = {}  # landmark id -> newest keyframe observing it
        self._kf_pending: dict[int, np.ndarray] = {}
        self._lm_pending: set[int] = set()

    # ------------------------------------------------------------------ queries
    def has_keyframe(self, key: int) -> bool:
        """Keyframe is in the window (or queued)."""
        return key in self._kf_live or key in self._kf_pending

    def has_landmark(self, lid: int) -> bool:
        """Landmark is in the window (or queued); False once marginalised."""
        return lid in self._lm_live or lid in self._lm_pending

    def was_marginalized(self, lid: int) -> bool:
        return lid in self._lm_ever and not self.has_landmark(lid)

    def forget(self, lids) -> None:
        """Drop bookkeeping of landmarks whose tracks ended (they are never re-added)."""
        for i in lids:
            if not self.has_landmark(i):
                self._lm_last_obs.pop(i, None)
                self._lm_ever.discard(i)

    def pose(self, key: int) -> np.ndarray | None:
        if key in self._kf_live:
            return self._estimate.atPose3(pose_key(key)).matrix()
        return self._kf_pending.get(key)

    def stats(self) -> dict[str, int]:
        """Sizes of the window and of the bookkeeping (all bounded by the lag)."""
        return {
            "keyframes": len(self._kf_live),
            "landmarks": len(self._lm_live),
            "bookkeeping": len(self._lm_last_obs) + len(self._lm_ever) + len(self._lm_sym),
        }

    def keyframe_poses(self) -> dict[int, np.ndarray]:
        """Smoothed ``world_T_camera`` of every keyframe in the window."""
        return {k: self._estimate.atPose3(pose_key(k)).matrix() for k in self._kf_live}

    def landmarks(self) -> dict[int, np.ndarray]:
        """Smoothed world point of every landmark in the window."""
        return {i: np.asarray(self._estimate.atPoint3(self._lkey(i))) for i in self._lm_live}

    def _lkey(self, lid: int) -> int:
        return landmark_key(self._lm_sym[lid])

    # ------------------------------------------------------------------ building
    def add_keyframe(
        self,
        key: int,
        pose: np.ndarray,
        prior: bool = False,
        scale_from: int | None = None,
        odometry_from: int | None = None,
    ) -> None:
        """Queue keyframe ``key`` with initial ``world_T_camera`` ``pose``.

        ``prior``: fix it (gauge). ``scale_from``: a tight range factor to that keyframe, fixing
        the scale to the current distance. ``odometry_from``: a weak between factor from that
        keyframe (its current estimate to ``pose``) so the window never becomes singular.
        """
        cfg = self.config
        pose = np.asarray(pose, np.float64)
        if pose.shape != (4, 4):
            raise ValueError(f"pose must have shape (4, 4), got {pose.shape}")
        if self.has_keyframe(key):
            raise ValueError(f"keyframe {key} was already added")
        P = gtsam.Pose3(pose)
        self._values.insert(pose_key(key), P)
        self._stamps[pose_key(key)] = float(key)
        self._kf_pending[key] = pose
        if prior:
            noise = gtsam.noiseModel.Isotropic.Sigma(6, cfg.prior_sigma)
            self._graph.add(gtsam.PriorFactorPose3(pose_key(key), P, noise))
        for other, kind in ((scale_from, "scale"), (odometry_from, "odometry")):
            if other is None:
                continue
            ref = self.pose(other)
            if ref is None:
                raise ValueError(f"{kind} reference keyframe {other} is not in the window")
            rel = np.linalg.inv(ref) @ pose
            dist = float(np.linalg.norm(rel[:3, 3]))
            if kind == "scale":
                noise = gtsam.noiseModel.Isotropic.Sigma(1, cfg.scale_sigma)
                self._graph.add(gtsam.RangeFactorPose3(pose_key(other), pose_key(key), dist, noise))
            else:
                ts = cfg.odometry_trans_sigma * dist + 0.01
                sig = np.array([cfg.odometry_rot_sigma] * 3 + [ts] * 3)
                noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
                self._graph.add(
                    gtsam.BetweenFactorPose3(
                        pose_key(other), pose_key(key), gtsam.Pose3(rel), noise
                    )
                )

    def add_landmark(
        self, lid: int, point: np.ndarray, observations: list[tuple[int, np.ndarray]]
    ) -> bool:
        """Queue landmark ``lid`` at world ``point`` with its ``(keyframe, normalised xy)``.

        Needs two observations by keyframes in the window; returns False (nothing queued)
        otherwise or when the landmark exists already.
        """
        if self.has_landmark(lid):
            return False
        # a landmark that was marginalised before only takes observations it did not use
        after = self._lm_last_obs.get(lid, -1) if self.config.marginalize_landmarks_early else -1
        obs = [(k, uv) for k, uv in observations if self.has_keyframe(k) and k > after]
        if len({k for k, _ in obs}) < 2:
            return False
        point = np.asarray(point, np.float64).reshape(3)
        if not np.all(np.isfinite(point)):
            return False
        self._lm_sym[lid] = self._lm_count
        self._lm_count += 1
        self._values.insert(self._lkey(lid), gtsam.Point3(point))
        if self.config.landmark_prior_scale > 0:
            first = self.pose(obs[0][0])
            dist = float(np.linalg.norm(point - first[:3, 3])) if first is not None else 1.0
            sigma = max(self.config.landmark_prior_scale * dist, 1e-3)
            noise = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
            self._graph.add(gtsam.PriorFactorPoint3(self._lkey(lid), gtsam.Point3(point), noise))
        self._lm_pending.add(lid)
        self._lm_ever.add(lid)
        pick = min if self.config.marginalize_landmarks_early else max
        self._stamps[self._lkey(lid)] = float(pick(k for k, _ in obs))
        for k, uv in obs:
            self._add_projection(k, lid, uv)
        self._lm_last_obs[lid] = max(k for k, _ in obs)
        return True

    def add_observation(self, key: int, lid: int, uv: np.ndarray) -> bool:
        """Queue an observation (normalised xy) of an existing landmark by keyframe ``key``."""
        if not (self.has_landmark(lid) and self.has_keyframe(key)):
            return False
        self._add_projection(key, lid, uv)
        self._lm_last_obs[lid] = max(self._lm_last_obs.get(lid, -1), key)
        if not self.config.marginalize_landmarks_early:
            self._stamps[self._lkey(lid)] = float(key)
        return True

    def _add_projection(self, key: int, lid: int, uv: np.ndarray) -> None:
        m = np.asarray(uv, np.float64).reshape(2) * self.focal
        factor = gtsam.GenericProjectionFactorCal3_S2(
            m, self._pix_noise, pose_key(key), self._lkey(lid), self._K
        )
        self._graph.add(factor)

    # ------------------------------------------------------------------ solving
    def update(self) -> None:
        """Optimise the window with everything queued; marginalise what fell out of the lag.

        Raises ``RuntimeError`` (gtsam's exceptions) when the system is degenerate.
        """
        graph, values, stamps = self._graph, self._values, self._stamps
        self._graph, self._values, self._stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        self._smoother.update(graph, values, stamps)
        self._estimate = self._smoother.calculateEstimate()
        keys = set(self._estimate.keys())
        self._kf_live = {k for k in self._kf_live | set(self._kf_pending) if pose_key(k) in keys}
        self._lm_live = {i for i in self._lm_live | self._lm_pending if self._lkey(i) in keys}
        for i in [i for i in self._lm_sym if i not in self._lm_live]:
            del self._lm_sym[i]
        # bound memory: a landmark whose newest observation is older than the window would take
        # every window observation anyway when re-added, so its bookkeeping can go
        oldest = min(self._kf_live) if self._kf_live else 0
        stale = [i for i, k in self._lm_last_obs.items() if k < oldest and i not in self._lm_live]
        for i in stale:
            del self._lm_last_obs[i]
            self._lm_ever.discard(i)
        self._kf_pending.clear()
        self._lm_pending.clear()


def bundle_adjust(
    poses: dict[int, np.ndarray],
    points: dict[int, np.ndarray],
    observations: list[tuple[int, int, np.ndarray]],
    focal: float,
    fixed: int,
    scale_pair: tuple[int, int] | None = None,
    config: SmootherConfig | None = None,
    iterations: int = 20,
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Batch Levenberg-Marquardt bundle adjustment (e.g. of the initialisation window).

    ``poses``: frame -> ``world_T_camera``; ``points``: landmark -> world point;
    ``observations``: ``(frame, landmark, normalised xy)``. Pose ``fixed`` is held (gauge) and,
    with ``scale_pair``, the distance between those two poses (scale). Landmarks seen fewer
    than twice and poses without observations are returned unchanged. Robust noise and
    landmark priors as in :class:`KeyframeSmoother`. On a degenerate system (gtsam raises) the
    input is returned.
    """
    cfg = config or SmootherConfig()
    if fixed not in poses:
        raise ValueError(f"fixed pose {fixed} is not among the poses")
    count: dict[int, int] = {}
    for f, lid, _ in observations:
        if f in poses and lid in points:
            count[lid] = count.get(lid, 0) + 1
    use = {lid for lid, c in count.items() if c >= 2}
    if not use:
        return dict(poses), dict(points)
    K = gtsam.Cal3_S2(focal, focal, 0.0, 0.0, 0.0)
    pix = pixel_noise(cfg)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    seen_frames = set()
    for f, lid, uv in observations:
        if f in poses and lid in use:
            m = np.asarray(uv, np.float64).reshape(2) * focal
            graph.add(
                gtsam.GenericProjectionFactorCal3_S2(m, pix, pose_key(f), landmark_key(lid), K)
            )
            seen_frames.add(f)
    seen_frames.add(fixed)
    for f in seen_frames:
        values.insert(pose_key(f), gtsam.Pose3(np.asarray(poses[f], np.float64)))
    for lid in use:
        X = np.asarray(points[lid], np.float64)
        values.insert(landmark_key(lid), gtsam.Point3(X))
        if cfg.landmark_prior_scale > 0:
            d = max(cfg.landmark_prior_scale * float(np.linalg.norm(X - poses[fixed][:3, 3])), 1e-3)
            graph.add(
                gtsam.PriorFactorPoint3(
                    landmark_key(lid), X, gtsam.noiseModel.Isotropic.Sigma(3, d)
                )
            )
    graph.add(
        gtsam.PriorFactorPose3(
            pose_key(fixed),
            gtsam.Pose3(poses[fixed]),
            gtsam.noiseModel.Isotropic.Sigma(6, cfg.prior_sigma),
        )
    )
    if scale_pair is not None and all(f in seen_frames for f in scale_pair):
        a, b = scale_pair
        dist = float(np.linalg.norm(poses[b][:3, 3] - poses[a][:3, 3]))
        noise = gtsam.noiseModel.Isotropic.Sigma(1, cfg.scale_sigma)
        graph.add(gtsam.RangeFactorPose3(pose_key(a), pose_key(b), dist, noise))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    try:
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError:
        return dict(poses), dict(points)
    out_poses = dict(poses)
    out_points = dict(points)
    for f in seen_frames:
        out_poses[f] = result.atPose3(pose_key(f)).matrix()
    for lid in use:
        out_points[lid] = np.asarray(result.atPoint3(landmark_key(lid)))
    return out_poses, out_points
