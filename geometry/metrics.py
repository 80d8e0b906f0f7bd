"""Trajectory alignment (Umeyama) and error metrics: ATE, RPE and the KITTI odometry error.

Estimated and reference trajectories are compared pose by pose: they must have the
same length, pose i of one corresponding to pose i of the other (use
``Trajectory.associate`` first when they are sampled at different times).
Distances are in the reference's units (metres for TUM / KITTI / EuRoC).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from geometry.so3 import make_pose, rotation_angle, se3_inverse
from geometry.trajectory import Trajectory

__all__ = [
    "ATE",
    "KITTI_LENGTHS",
    "RPE",
    "KittiError",
    "absolute_trajectory_error",
    "align_trajectory",
    "ate_rmse",
    "estimate_alignment",
    "kitti_error",
    "path_length",
    "relative_pose_error",
    "umeyama_alignment",
]

AlignMode = Literal["sim3", "se3", "scale", "none"]
_MODES = ("sim3", "se3", "scale", "none")


def umeyama_alignment(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``(s, R, t)`` with ``dst ~= s * R @ src + t`` (Umeyama 1991).

    ``src``, ``dst``: (N, 3), N >= 3 not all collinear for a unique rotation.
    Without scale, ``s`` is 1.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != dst.shape:
        raise ValueError(
            f"umeyama_alignment needs src and dst of the same shape (N, 3), got "
            f"{src.shape} and {dst.shape}"
        )
    if len(src) < 3:
        raise ValueError(f"umeyama_alignment needs at least 3 points, got {len(src)}")
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise ValueError("umeyama_alignment got NaN or inf points")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = np.mean(np.sum(xs * xs, axis=1))
    if var_s < 1e-24:
        raise ValueError("umeyama_alignment: source points are all identical (no spread)")
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def _check_pair(est: Trajectory, ref: Trajectory) -> None:
    if len(est) != len(ref):
        raise ValueError(
            f"estimate has {len(est)} poses but reference has {len(ref)}; associate them "
            "first (Trajectory.associate) so pose i of one matches pose i of the other"
        )
    if len(est) == 0:
        raise ValueError("cannot compare empty trajectories")


def estimate_alignment(
    est: Trajectory, ref: Trajectory, mode: AlignMode = "sim3"
) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, R, t)`` mapping ``est`` positions onto ``ref`` positions.

    ``sim3``: rotation, translation and scale; ``se3``: rotation and translation;
    ``scale``: scale only (about the origin, R = I, t = 0); ``none``: identity.
    """
    if mode not in _MODES:
        raise ValueError(f"unknown alignment mode {mode!r}; use one of {list(_MODES)}")
    _check_pair(est, ref)
    if mode == "none":
        return 1.0, np.eye(3), np.zeros(3)
    pe, pr = est.positions, ref.positions
    if mode == "scale":
        den = float(np.sum(pe * pe))
        if den < 1e-24:
            raise ValueError("scale alignment: estimated positions are all at the origin")
        return float(np.sum(pe * pr) / den), np.eye(3), np.zeros(3)
    return umeyama_alignment(pe, pr, with_scale=(mode == "sim3"))


def align_trajectory(est: Trajectory, ref: Trajectory, mode: AlignMode = "sim3") -> Trajectory:
    """``est`` moved (and for ``sim3`` / ``scale`` rescaled) onto ``ref``."""
    s, R, t = estimate_alignment(est, ref, mode)
    return est.transformed(make_pose(R, t), scale=s)


@dataclass
class ATE:
    """Absolute trajectory error (position only) after alignment."""

    rmse: float
    mean: float
    median: float
    max: float
    errors: np.ndarray = field(repr=False)  # (N,) per-pose position errors
    scale: float = 1.0  # the alignment scale applied to the estimate


def absolute_trajectory_error(est: Trajectory, ref: Trajectory, align: AlignMode = "sim3") -> ATE:
    """Per-pose position error after aligning ``est`` to ``ref`` (see ``estimate_alignment``)."""
    s, R, t = estimate_alignment(est, ref, align)
    aligned = est.transformed(make_pose(R, t), scale=s)
    err = np.linalg.norm(aligned.positions - ref.positions, axis=1)
    return ATE(
        rmse=float(np.sqrt(np.mean(err**2))),
        mean=float(err.mean()),
        median=float(np.median(err)),
        max=float(err.max()),
        errors=err,
        scale=s,
    )


def ate_rmse(est: Trajectory, ref: Trajectory, align: AlignMode = "sim3") -> float:
    """RMSE of the position error after alignment (reference units, e.g. metres)."""
    return absolute_trajectory_error(est, ref, align).rmse


@dataclass
class RPE:
    """Relative pose error over pose pairs (i, i + delta)."""

    trans_rmse: float
    rot_rmse_deg: float
    trans_mean: float
    rot_mean_deg: float
    delta: int = 1
    trans_errors: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    rot_errors_deg: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


def relative_pose_error(
    est: Trajectory, ref: Trajectory, delta: int = 1, align: AlignMode = "sim3"
) -> RPE:
    """Error of the relative motions ``inv(P_i) P_{i+delta}``, estimate vs reference.

    E_i = inv(ref_rel_i) est_rel_i; translation error |t(E_i)|, rotation error angle(E_i).
    A rigid alignment does not change relative motions; ``sim3`` / ``scale`` rescale
    the estimate's translations by the fitted scale first (needed for monocular VO).
    """
    if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)) or delta < 1:
        raise ValueError(f"RPE delta must be a positive integer (frames), got {delta!r}")
    _check_pair(est, ref)
    if len(est) <= delta:
        raise ValueError(f"RPE with delta={delta} needs more than {delta} poses, got {len(est)}")
    if align not in _MODES:
        raise ValueError(f"unknown alignment mode {align!r}; use one of {list(_MODES)}")
    s = estimate_alignment(est, ref, align)[0] if align in ("sim3", "scale") else 1.0
    pe = est.poses.copy()
    pe[:, :3, 3] *= s
    pr = ref.poses
    rel_e = se3_inverse(pe[:-delta]) @ pe[delta:]
    rel_r = se3_inverse(pr[:-delta]) @ pr[delta:]
    E = se3_inverse(rel_r) @ rel_e
    te = np.linalg.norm(E[:, :3, 3], axis=1)
    re = np.degrees(np.atleast_1d(rotation_angle(E[:, :3, :3])))
    return RPE(
        trans_rmse=float(np.sqrt(np.mean(te**2))),
        rot_rmse_deg=float(np.sqrt(np.mean(re**2))),
        trans_mean=float(te.mean()),
        rot_mean_deg=float(re.mean()),
        delta=int(delta),
        trans_errors=te,
        rot_errors_deg=re,
    )


def path_length(traj: Trajectory) -> float:
    """Total distance travelled by the camera centre."""
    if len(traj) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(traj.positions, axis=0), axis=1)))


# Segment lengths of the KITTI odometry benchmark (100-800), preceded by shorter ones so that
# sequences of a few hundred metres or less get the metric too.
KITTI_LENGTHS = (25.0, 50.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


@dataclass
class KittiError:
    """The KITTI odometry error: relative pose error over path segments of fixed lengths.

    ``trans_percent``: mean translation error, % of the segment length; ``rot_deg_per_100``:
    mean rotation error in degrees per 100 units of segment length (deg / 100 m); both
    averaged over every segment (every start frame and every length in ``lengths``).
    ``per_length``: length -> (trans %, rot deg / 100, segments) for each length alone.
    """

    trans_percent: float
    rot_deg_per_100: float
    lengths: tuple[float, ...]
    segments: int
    per_length: dict[float, tuple[float, float, int]] = field(default_factory=dict, repr=False)


def kitti_error(
    est: Trajectory,
    ref: Trajectory,
    lengths: tuple[float, ...] | None = None,
    align: AlignMode = "sim3",
    step: int = 1,
) -> KittiError:
    """The KITTI devkit's odometry error of ``est`` against ``ref``.

    For each start frame ``i`` (every ``step``-th) and each segment length ``L``, the end
    frame ``j`` is the first whose distance along the reference path from ``i`` exceeds
    ``L``; the segment's error is ``E = inv(ref_i^-1 ref_j) est_i^-1 est_j``, scored as
    ``|t(E)| / L`` and ``angle(E) / L`` (the devkit divides by the nominal ``L``). Start
    frames with no such ``j`` give no segment. ``lengths`` defaults to the `KITTI_LENGTHS`
    that the reference path is long enough for; ValueError when it is shorter than all of
    them. ``align`` as for `relative_pose_error`: ``sim3`` / ``scale`` rescale the
    estimate's translations by the fitted scale first (monocular VO has no scale).
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ValueError(f"kitti_error step must be a positive integer (frames), got {step!r}")
    if align not in _MODES:
        raise ValueError(f"unknown alignment mode {align!r}; use one of {list(_MODES)}")
    _check_pair(est, ref)
    steps = np.linalg.norm(np.diff(ref.positions, axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    total = float(dist[-1])
    if lengths is None:
        lengths = tuple(L for L in KITTI_LENGTHS if L < total)
        if not lengths:
            raise ValueError(
                f"reference path of {total:.4g} is shorter than the shortest KITTI segment "
                f"({KITTI_LENGTHS[0]:g}); pass shorter lengths="
            )
    lengths = tuple(float(L) for L in lengths)
    if not lengths or min(lengths) <= 0:
        raise ValueError(f"kitti_error lengths must be positive, got {lengths!r}")
    s = estimate_alignment(est, ref, align)[0] if align in ("sim3", "scale") else 1.0
    pe = est.poses.copy()
    pe[:, :3, 3] *= s
    pr = ref.poses
    starts = np.arange(0, len(ref), step)
    per_length: dict[float, tuple[float, float, int]] = {}
    trans, rot = [], []
    for L in lengths:
        ends = np.searchsorted(dist, dist[starts] + L, side="right")
        ok = ends < len(ref)
        i, j = starts[ok], ends[ok]
        if not len(i):
            per_length[L] = (float("nan"), float("nan"), 0)
            continue
        rel_r = se3_inverse(pr[i]) @ pr[j]
        rel_e = se3_inverse(pe[i]) @ pe[j]
        E = se3_inverse(rel_r) @ rel_e
        t_err = np.linalg.norm(E[:, :3, 3], axis=1) / L
        r_err = np.degrees(np.atleast_1d(rotation_angle(E[:, :3, :3]))) / L
        per_length[L] = (100.0 * float(t_err.mean()), 100.0 * float(r_err.mean()), len(i))
        trans.append(t_err)
        rot.append(r_err)
    if not trans:
        raise ValueError(
            f"reference path of {total:.4g} is shorter than every segment length {lengths}"
        )
    t_all, r_all = np.concatenate(trans), np.concatenate(rot)
    return KittiError(
        trans_percent=100.0 * float(t_all.mean()),
        rot_deg_per_100=100.0 * float(r_all.mean()),
        lengths=lengths,
        segments=len(t_all),
        per_length=per_length,
    )
