"""`SmootherConfig`, and the gtsam pieces both smoothers build their factors from: the
variable keys of keyframe poses and landmarks, and the robust pixel noise of an observation."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

__all__ = ["SmootherConfig", "landmark_key", "pixel_noise", "pose_key"]


@dataclass
class SmootherConfig:
    """Settings of the keyframe smoother, either backend (see ``make_smoother``)."""

    lag_keyframes: int = 12  # keyframes kept in the optimisation window
    # "window" backend: keyframes before the window kept, held at their poses; their
    # observations of the window's landmarks still constrain them (long tracks: long baselines)
    held_keyframes: int = 12
    pixel_sigma: float = 1.0  # observation noise, px
    # "cauchy" | "huber" | "none": the learned tracker's wrong matches pass the geometric
    # checks, and Cauchy gives them less weight than Huber
    robust: str = "cauchy"
    robust_k: float = 1.5  # kernel width in sigmas
    prior_sigma: float = 1e-4  # first-keyframe prior (rad and map units)
    scale_sigma: float = 1e-3  # first-baseline range factor, map units
    odometry_rot_sigma: float = 0.1  # weak between-keyframe factor, rad (keeps it well-posed)
    odometry_trans_sigma: float = 0.5  # fraction of the step length (+ 0.01 map units)
    iterations: int = 10  # Levenberg-Marquardt iterations per update, at most
    # at most this many iterations of the bundle adjustment of the whole map at the end of a
    # run (Odometry.finish: every kept keyframe, ended tracks' landmarks included); 0 = none
    final_iterations: int = 50
    # that adjustment also fits the focal length, kept where it lies over 5 sigma from the
    # camera's: for a camera without a trusted calibration (why off: design_decisions.md)
    final_refine_focal: bool = False
    # "window": sliding-window bundle adjustment (geometry.window_ba: no scale locked in by
    # early linearisation); "batch" / "isam2": gtsam's Batch / Incremental FixedLagSmoother
    backend: str = "window"
    # fixed-lag backends: weak prior on each new landmark, sigma = this x its distance to the
    # first camera seeing it (keeps a landmark behind a camera from making it indeterminate)
    landmark_prior_scale: float = 1.0
    # True: a landmark is marginalised with the oldest keyframe observing it, so marginal
    # factors connect poses only (cheap); False: it lives while observed (dense marginals)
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
