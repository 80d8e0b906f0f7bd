"""`SmootherConfig`, and the gtsam pieces both smoothers build their factors from: the
variable keys of keyframe poses and landmarks, and the robust pixel noise of an observation."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

__all__ = ["SmootherConfig", "landmark_key", "pixel_noise", "pose_key"]


@dataclass
class SmootherConfig:
    """Settings of :class:`KeyframeSmoother`."""

    lag_keyframes: int = 12  # keyframes kept in the optimisation window
    # "window" backend: keyframes before the window kept, held at their poses; their
    # observations of the window's landmarks still constrain them (long tracks: long baselines)
    held_keyframes: int = 12
    pixel_sigma: float = 1.0  # observation noise, px
    # "cauchy" | "huber" | "none". Cauchy (commit after 4b50e30): the learned tracker's
    # wrong matches pass the geometric checks, and Cauchy gives them less weight than Huber;
    # tuning seeds (ATE % of path, fast 1/2/3/6/7/8 + handheld 1/2 + illumination 1/2):
    # learned better on 9 of 10 (the other equal), KLT on 6 of 10
    robust: str = "cauchy"
    robust_k: float = 1.5  # kernel width in sigmas
    prior_sigma: float = 1e-4  # first-keyframe prior (rad and map units)
    scale_sigma: float = 1e-3  # first-baseline range factor, map units
    odometry_rot_sigma: float = 0.1  # weak between-keyframe factor, rad (keeps it well-posed)
    odometry_trans_sigma: float = 0.5  # fraction of the step length (+ 0.01 map units)
    iterations: int = 10  # Levenberg-Marquardt iterations per update, at most
    # "window": sliding-window bundle adjustment (geometry.window_ba, the default: no marginal
    # factors, so no scale locked in by early linearisation); fixed-lag smoothers:
    # "batch": BatchFixedLagSmoother (Levenberg-Marquardt: robust to weak landmarks); "isam2":
    # IncrementalFixedLagSmoother (measured similar accuracy to batch, ~30 % faster)
    backend: str = "window"
    # fixed-lag backends: weak prior on each new landmark, sigma = this x its distance to the
    # first camera seeing it: keeps a landmark that drifts behind a camera (its projection
    # factors then give no information) from making the marginalisation indeterminate
    landmark_prior_scale: float = 1.0
    # True: a landmark is marginalised with the oldest keyframe that observes it, so marginal
    # factors connect poses only (cheap). False: it lives while observed, which fills the
    # marginal of every dropped keyframe densely with landmarks (measured 100 -> 600 ms per
    # update at 8 keyframes x 350 landmarks).
    marginalize_landmarks_early: bool = True


def pixel_noise(cfg: SmootherConfig):
    """Observation noise of a projection factor: ``pixel_sigma``, robust as ``cfg.robust``."""
    base = gtsam.noiseModel.Isotropic.Sigma(2, cfg.pixel_sigma)
    if cfg.robust == "none":
        return base
    kernels = {
        "huber": gtsam.noiseModel.mEstimator.Huber,
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
    }
    if cfg.robust not in kernels:
        raise ValueError(f"robust must be 'huber', 'cauchy' or 'none', got {cfg.robust!r}")
    return gtsam.noiseModel.Robust.Create(kernels[cfg.robust].Create(cfg.robust_k), base)


def pose_key(k: int) -> int:
    return gtsam.symbol("x", int(k))


def landmark_key(i: int) -> int:
    return gtsam.symbol("l", int(i))
