"""Two-view geometry on normalised image coordinates: essential matrix, pose, triangulation.

All functions take undistorted normalised coordinates ``(x/z, y/z)`` as ``(N, 2)`` arrays.
Relative poses follow OpenCV: ``X2 = R @ X1 + t`` maps points from camera 1 into camera 2
(``R, t`` is ``camera2_T_camera1``). Degenerate input (too few points, identical points, cv2
failures) gives a result with ``success=False`` and a ``message``; wrong shapes raise
``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = [
    "EssentialResult",
    "RelativePose",
    "RotationFit",
    "Triangulation",
    "essential_from_pose",
    "estimate_essential",
    "refine_pose",
    "fit_rotation",
    "parallax_angles",
    "projection_matrix",
    "recover_pose",
    "rotation_compensated_flow",
    "sampson_error",
    "sampson_jacobian",
    "triangulate",
]

MIN_ESSENTIAL_POINTS = 5


def _points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) (normalised x/z, y/z), got {arr.shape}")
    return arr


def _pair(n1: np.ndarray, n2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = _points(n1, "n1"), _points(n2, "n2")
    if len(a) != len(b):
        raise ValueError(f"n1 and n2 must have the same length, got {len(a)} and {len(b)}")
    return a, b


def _rays(n: np.ndarray) -> np.ndarray:
    r = np.concatenate([n, np.ones((len(n), 1))], axis=1)
    return r / np.linalg.norm(r, axis=1, keepdims=True)


def _finite_mask(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)


def _degenerate(a: np.ndarray, b: np.ndarray, ok: np.ndarray) -> str | None:
    if ok.sum() < MIN_ESSENTIAL_POINTS:
        return f"only {int(ok.sum())} finite correspondences, need {MIN_ESSENTIAL_POINTS}"
    spread = max(np.ptp(a[ok], axis=0).max(), np.ptp(b[ok], axis=0).max())
    if spread < 1e-9:
        return "all points are identical"
    return None


@dataclass
class EssentialResult:
    """Essential matrix from RANSAC; ``inliers`` is per input correspondence."""

    success: bool
    E: np.ndarray  # (3, 3); zeros when not successful
    inliers: np.ndarray  # (N,) bool
    message: str = ""

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())


def estimate_essential(
    n1: np.ndarray,
    n2: np.ndarray,
    threshold_px: float = 1.0,
    focal_px: float = 500.0,
    confidence: float = 0.999,
    max_iters: int = 1000,
) -> EssentialResult:
    """Essential matrix by ``cv2.USAC_MAGSAC`` on normalised coordinates.

    ``threshold_px`` is the inlier threshold in pixels; it is divided by ``focal_px`` to get
    normalised units. (``cv2.RANSAC`` is not used: it throws solvePoly assertions in cv2 5.x.)
    """
    a, b = _pair(n1, n2)
    if threshold_px <= 0 or focal_px <= 0:
        raise ValueError(
            f"threshold_px and focal_px must be > 0, got {threshold_px} and {focal_px}"
        )
    n = len(a)
    ok = _finite_mask(a, b)
    fail = EssentialResult(False, np.zeros((3, 3)), np.zeros(n, dtype=bool))
    problem = _degenerate(a, b, ok)
    if problem:
        fail.message = problem
        return fail
    try:
        E, mask = cv2.findEssentialMat(
            a[ok],
            b[ok],
            np.eye(3),
            method=cv2.USAC_MAGSAC,
            prob=confidence,
            threshold=threshold_px / focal_px,
            maxIters=max_iters,
        )
    except cv2.error as exc:  # degenerate configurations inside OpenCV
        fail.message = f"cv2.findEssentialMat failed: {str(exc).strip().splitlines()[-1]}"
        return fail
    if E is None or mask is None or E.shape[0] < 3:
        fail.message = "cv2.findEssentialMat found no model"
        return fail
    inliers = np.zeros(n, dtype=bool)
    inliers[np.flatnonzero(ok)] = mask.ravel().astype(bool)
    if inliers.sum() < MIN_ESSENTIAL_POINTS:
        fail.message = f"only {int(inliers.sum())} inliers"
        fail.inliers = inliers
        return fail
    return EssentialResult(True, np.asarray(E[:3], dtype=np.float64), inliers)


@dataclass
class RelativePose:
    """``camera2_T_camera1`` as ``R`` (3,3) and unit ``t`` (3,); ``inliers`` passed cheirality."""

    success: bool
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray  # (N,) bool
    message: str = ""

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def T(self) -> np.ndarray:
        """4x4 ``camera2_T_camera1``."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.R, self.t
        return out


def recover_pose(
    E: np.ndarray,
    n1: np.ndarray,
    n2: np.ndarray,
    mask: np.ndarray | None = None,
    distance_thresh: float = 1000.0,
    refine: bool = True,
    inlier_threshold: float = 0.002,
    adaptive: bool = False,
) -> RelativePose:
    """Pick the one of four ``(R, t)`` decompositions of ``E`` with most points in front.

    With ``refine`` the chosen pose is polished by :func:`refine_pose` on the cheirality
    inliers, then the inliers are re-selected among all finite points (Sampson error below
    ``inlier_threshold``, normalised units, and positive depth in both views) and the pose is
    polished again: MAGSAC's mask alone leaves a larger rotation error than needed.
    With ``adaptive`` the re-selection threshold is 3 robust sigmas of the first refinement's
    residuals, between a quarter of ``inlier_threshold`` and ``inlier_threshold``: accurate
    tracks then shed the few slightly-off ones (occlusion edges, drift) that bias a small
    baseline's pose.

    ``distance_thresh`` (in units of the unit-length baseline) is large on purpose: OpenCV's
    default of 50 picks flipped poses when the scene is deep relative to the baseline.
    """
    a, b = _pair(n1, n2)
    E = np.asarray(E, dtype=np.float64)
    if E.shape != (3, 3):
        raise ValueError(f"E must have shape (3, 3), got {E.shape}")
    n = len(a)
    use = _finite_mask(a, b)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool).ravel()
        if mask.shape != (n,):
            raise ValueError(f"mask must have shape ({n},), got {mask.shape}")
        use &= mask
    fail = RelativePose(False, np.eye(3), np.zeros(3), np.zeros(n, dtype=bool))
    if use.sum() < MIN_ESSENTIAL_POINTS or not np.all(np.isfinite(E)) or np.abs(E).max() == 0:
        fail.message = f"{int(use.sum())} usable points or an invalid E"
        return fail
    try:
        count, R, t, pmask, _ = cv2.recoverPose(
            E, a[use], b[use], np.eye(3), distanceThresh=distance_thresh
        )
    except cv2.error as exc:
        fail.message = f"cv2.recoverPose failed: {str(exc).strip().splitlines()[-1]}"
        return fail
    inliers = np.zeros(n, dtype=bool)
    inliers[np.flatnonzero(use)] = pmask.ravel() > 0
    if count < MIN_ESSENTIAL_POINTS:
        fail.message = f"only {count} points in front of both cameras"
        fail.inliers = inliers
        return fail
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64).ravel()
    if refine:
        R, t = refine_pose(R, t, a[inliers], b[inliers], huber=inlier_threshold)
        finite = _finite_mask(a, b)
        thr = inlier_threshold
        if adaptive:
            r = np.abs(sampson_error(essential_from_pose(R, t), a[inliers], b[inliers]))
            sigma = 1.4826 * float(np.median(r))
            thr = float(np.clip(3.0 * sigma, 0.25 * inlier_threshold, inlier_threshold))
        for _ in range(2):
            err = np.full(n, np.inf)
            err[finite] = np.abs(sampson_error(essential_from_pose(R, t), a[finite], b[finite]))
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            tri = triangulate(np.eye(4)[:3], T[:3], a, b, np.inf, 0.0)
            cand = finite & (err < thr) & (tri.depth > 0)
            with np.errstate(invalid="ignore"):
                cand &= (tri.points @ R.T + t)[:, 2] > 0
            if cand.sum() < MIN_ESSENTIAL_POINTS:
                break
            inliers = cand
            R, t = refine_pose(R, t, a[inliers], b[inliers], huber=thr)
    return RelativePose(True, R, t, inliers)


def median_sampson(R: np.ndarray, t: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> float:
    """Median absolute Sampson error of ``(R, t)`` over the finite matches (least median of
    squares: it scores how precisely the model fits, and a few wrong matches do not count)."""
    a, b = _pair(n1, n2)
    ok = _finite_mask(a, b)
    if not ok.any():
        return float("inf")
    return float(np.median(np.abs(sampson_error(essential_from_pose(R, t), a[ok], b[ok]))))


def _sphere(count: int) -> np.ndarray:
    """``count`` unit vectors spread evenly over a half sphere (Fibonacci lattice, z >= 0):
    the essential matrix does not tell t from -t."""
    i = np.arange(count) + 0.5
    z = i / count
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclass
class PoseCandidate:
    """A refined two-view pose, where it started from, and its :func:`median_sampson`."""

    name: str
    pose: RelativePose
    cost: float


def relative_pose_candidates(
    rel: RelativePose,
    n1: np.ndarray,
    n2: np.ndarray,
    inlier_threshold: float,
    starts: list[tuple[str, np.ndarray, np.ndarray]] = (),
    rotation: np.ndarray | None = None,
    directions: int = 200,
    keep: int = 3,
    incumbent: tuple[str, np.ndarray, np.ndarray] | None = None,
) -> list[PoseCandidate]:
    """``rel`` (from :func:`recover_pose`, named "ransac") and the poses refined from other
    starts, in this order: ``incumbent``, ``starts`` (``(name, R, t)`` each), and with
    ``rotation`` (the rotation-only fit) that rotation with the ``keep`` best of
    ``directions`` translation directions ("the rotation-only fit"). Each start is refined
    by :func:`recover_pose` on its own inliers; starts whose refinement fails are left out
    (as is ``rel`` where it failed)."""
    a, b = _pair(n1, n2)
    finite = _finite_mask(a, b)

    def refine(R, t) -> RelativePose:  # recover_pose on the start's own inliers
        E = essential_from_pose(R, t)
        mask = np.zeros(len(a), bool)
        mask[finite] = np.abs(sampson_error(E, a[finite], b[finite])) < inlier_threshold
        return recover_pose(E, a, b, mask, inlier_threshold=inlier_threshold, adaptive=True)

    out = [PoseCandidate("ransac", rel, median_sampson(rel.R, rel.t, a, b))] if rel.success else []
    todo = ([incumbent] if incumbent is not None else []) + list(starts)
    if rotation is not None and directions > 0:
        dirs = _sphere(directions)
        costs = [median_sampson(rotation, d, a, b) for d in dirs]
        todo += [("the rotation-only fit", rotation, dirs[k]) for k in np.argsort(costs)[:keep]]
    for name, R, t in todo:
        alt = refine(R, t)
        if alt.success:
            out.append(PoseCandidate(name, alt, median_sampson(alt.R, alt.t, a, b)))
    return out


def best_relative_pose(
    rel: RelativePose,
    n1: np.ndarray,
    n2: np.ndarray,
    inlier_threshold: float,
    margin: float = 0.5,
    **starts,
) -> tuple[RelativePose, str]:
    """``rel`` (from :func:`recover_pose`) or a better-scoring pose refined from other starts:
    :func:`choose_relative_pose` of :func:`relative_pose_candidates` (``starts`` are its
    keyword arguments: ``starts``, ``rotation``, ``directions``, ``keep``, ``incumbent``).

    At a small baseline the rotation and the translation direction trade off: RANSAC's
    model and its refinement can settle in a local minimum with the translation tens of
    degrees off. Other starts: ``starts``, ``(name, R, t)`` (e.g. the previous
    frame's pose against the same reference) and, with ``rotation`` (the rotation-only
    fit), that rotation with the ``keep`` best of ``directions`` translation directions.
    The one with the lowest :func:`median_sampson` replaces ``rel`` only where that is below
    ``margin`` x ``rel``'s (one that fits about as well stays: a sound start is not
    perturbed). Not an inlier count: the wrong model bends to take in a few of the tracker's
    wrong matches and so counts more inliers at a 2 px threshold.
    ``incumbent``, ``(name, R, t)``: the previous frame's pose against the same reference,
    refined; it competes with ``rel`` with no margin, and the better of the two is the pose
    to beat. In a narrow view RANSAC can jump to a wrong pose that fits almost as well, and
    the first try can be the wrong one: so neither is favoured.
    Returns the pose and the start it came from: "ransac", a start's name, or "the
    rotation-only fit".
    """
    candidates = relative_pose_candidates(rel, n1, n2, inlier_threshold, **starts)
    incumbent = starts.get("incumbent")
    return choose_relative_pose(rel, candidates, margin, incumbent[0] if incumbent else None)


def choose_relative_pose(
    rel: RelativePose,
    candidates: list[PoseCandidate],
    margin: float = 0.5,
    incumbent: str | None = None,
) -> tuple[RelativePose, str]:
    """The choice of :func:`best_relative_pose` among ``candidates`` (of
    :func:`relative_pose_candidates` for ``rel``): the better of "ransac" and the candidate
    named ``incumbent``, replaced by another that scores below ``margin`` x its cost."""
    best, best_from = rel, "ransac"
    held_cost = np.inf
    rest = []
    for c in candidates:
        if c.name in ("ransac", incumbent):
            if c.cost < held_cost:
                best, best_from, held_cost = c.pose, c.name, c.cost
        else:
            rest.append(c)
    best_cost = margin * held_cost
    for c in rest:
        if c.cost < best_cost:
            best, best_from, best_cost = c.pose, c.name, c.cost
    return best, best_from


def essential_from_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``E = [t]x R`` for camera2_T_camera1 ``(R, t)``."""
    t = np.asarray(t, np.float64).ravel()
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return tx @ np.asarray(R, np.float64)


def sampson_error(E: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """Signed Sampson distance (normalised units) of each correspondence to ``E``."""
    a, b = _pair(n1, n2)
    x1 = np.concatenate([a, np.ones((len(a), 1))], axis=1)
    x2 = np.concatenate([b, np.ones((len(b), 1))], axis=1)
    Ex1, Etx2 = x1 @ E.T, x2 @ E
    num = np.sum(x2 * Ex1, axis=1)
    den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def _exp_so3(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _tangent(t: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal basis of the plane orthogonal to the unit vector ``t``."""
    helper = np.array([1.0, 0, 0]) if abs(t[0]) < 0.9 else np.array([0, 1.0, 0])
    tx = _skew(t)
    u = tx @ helper  # t x helper (np.cross is slower on single vectors)
    u /= np.linalg.norm(u)
    return np.stack([u, tx @ u], axis=1)


def _pose_step(R: np.ndarray, t: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose moved by ``d``: rotation increment d[:3] (left), t along its tangent d[3:]."""
    t2 = t + _tangent(t) @ d[3:]
    return _exp_so3(d[:3]) @ R, t2 / np.linalg.norm(t2)


def sampson_jacobian(
    R: np.ndarray, t: np.ndarray, x1: np.ndarray, x2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sampson errors (N,) of ``E = [t]x R`` and their analytic Jacobian (N, 5).

    ``x1, x2``: homogeneous normalised points (N, 3); ``t`` unit length. The five parameters
    are those of `_pose_step` at d = 0: dE/dw_k = [t]x [e_k]x R, dE/db_j = [b_j]x R with
    b_j the tangent basis of ``t``.
    """
    E = essential_from_pose(R, t)
    tx = _skew(t)
    gens = [tx @ _skew(e) @ R for e in np.eye(3)] + [_skew(b) @ R for b in _tangent(t).T]
    G = np.stack(gens)  # (5, 3, 3)
    Ex1, Etx2 = x1 @ E.T, x2 @ E
    num = np.sum(x2 * Ex1, axis=1)
    den = np.maximum(Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2, 1e-300)
    inv = 1.0 / np.sqrt(den)
    dEx1 = x1 @ G.transpose(0, 2, 1)  # (5, N, 3): dE_k x1
    dEtx2 = x2 @ G  # (5, N, 3): dE_k^T x2
    dnum = np.sum(x2 * dEx1, axis=-1)  # (5, N)
    dden = 2 * (
        Ex1[:, 0] * dEx1[..., 0]
        + Ex1[:, 1] * dEx1[..., 1]
        + Etx2[:, 0] * dEtx2[..., 0]
        + Etx2[:, 1] * dEtx2[..., 1]
    )
    J = dnum * inv - 0.5 * (num * inv**3) * dden
    return num * inv, J.T


def refine_pose(
    R: np.ndarray,
    t: np.ndarray,
    n1: np.ndarray,
    n2: np.ndarray,
    iterations: int = 20,
    huber: float = 0.003,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine a relative pose (``t`` unit length) by Levenberg-Marquardt on the Sampson error.

    Five parameters (rotation increment, translation direction on its tangent plane),
    Huber-weighted with threshold ``huber`` (normalised units), analytic Jacobian
    (`sampson_jacobian`). ``n1, n2`` should be inliers. MAGSAC's own final model is
    noticeably less accurate than this refinement.
    """
    a, b = _pair(n1, n2)
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64).ravel()
    t = t / np.linalg.norm(t)
    if len(a) < MIN_ESSENTIAL_POINTS:
        return R, t
    x1 = np.concatenate([a, np.ones((len(a), 1))], axis=1)
    x2 = np.concatenate([b, np.ones((len(b), 1))], axis=1)

    def cost_of(r: np.ndarray) -> float:
        return float(np.where(np.abs(r) <= huber, r**2, huber * (2 * np.abs(r) - huber)).sum())

    lam = 1e-3
    r, J = sampson_jacobian(R, t, x1, x2)
    cost = cost_of(r)
    for _ in range(iterations):
        w = np.where(np.abs(r) <= huber, 1.0, huber / np.maximum(np.abs(r), 1e-300))
        H = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        for _ in range(8):  # Levenberg-Marquardt damping
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            R_new, t_new = _pose_step(R, t, step)
            new_cost = cost_of(sampson_error(essential_from_pose(R_new, t_new), a, b))
            if new_cost < cost:
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        else:
            break
        converged = cost - new_cost < 1e-10 * cost
        R, t, cost = R_new, t_new, new_cost
        if converged:
            break
        r, J = sampson_jacobian(R, t, x1, x2)
    return R, t


@dataclass
class RotationFit:
    """Best pure rotation ``R`` (camera2_R_camera1) and its per-point residual angle (rad)."""

    R: np.ndarray
    residual: np.ndarray  # (N,) angle between R @ ray1 and ray2


def fit_rotation(n1: np.ndarray, n2: np.ndarray, mask: np.ndarray | None = None) -> RotationFit:
    """Least-squares rotation between the bearing vectors of two views (Kabsch)."""
    a, b = _pair(n1, n2)
    r1, r2 = _rays(a), _rays(b)
    use = np.ones(len(a), bool) if mask is None else np.asarray(mask, bool).ravel()
    if use.sum() < 2:
        return RotationFit(np.eye(3), np.full(len(a), np.inf))
    H = r1[use].T @ r2[use]
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return RotationFit(R, _angle(r1 @ R.T, r2))


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    cross = np.linalg.norm(np.cross(u, v), axis=1)
    return np.arctan2(cross, np.sum(u * v, axis=1))


def parallax_angles(R: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """Rotation-compensated parallax (rad) per point: angle between ``R @ ray1`` and ``ray2``.

    ``R`` is camera2_R_camera1. Pure rotation gives ~0 for every point.
    """
    a, b = _pair(n1, n2)
    return _angle(_rays(a) @ np.asarray(R, np.float64).T, _rays(b))


def rotation_compensated_flow(R: np.ndarray, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
    """Per-point displacement (normalised units) left after rotating view 1's points by ``R``."""
    a, b = _pair(n1, n2)
    r = np.concatenate([a, np.ones((len(a), 1))], axis=1) @ np.asarray(R, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        p = r[:, :2] / r[:, 2:3]
    return np.linalg.norm(p - b, axis=1)


def projection_matrix(camera_T_world: np.ndarray) -> np.ndarray:
    """3x4 normalised projection matrix ``[R | t]`` of a 4x4 ``camera_T_world``."""
    T = np.asarray(camera_T_world, np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"camera_T_world must have shape (4, 4), got {T.shape}")
    return T[:3].copy()


@dataclass
class Triangulation:
    """Triangulated world points with per-point validity and diagnostics."""

    points: np.ndarray  # (N, 3) world coordinates (NaN where the solve failed)
    valid: np.ndarray  # (N,) bool: in front of both cameras, small reprojection, enough parallax
    reprojection_error: np.ndarray  # (N,) max over both views, normalised units
    parallax: np.ndarray  # (N,) angle between the two viewing rays at the point, rad
    depth: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) depth in view 1

    @property
    def num_valid(self) -> int:
        return int(self.valid.sum())


def triangulate(
    P1: np.ndarray,
    P2: np.ndarray,
    n1: np.ndarray,
    n2: np.ndarray,
    max_reprojection: float = 0.004,
    min_parallax_deg: float = 0.5,
    max_depth: float = np.inf,
) -> Triangulation:
    """Linear (DLT) triangulation of correspondences seen by ``P1``, ``P2`` (3x4 ``[R|t]``).

    A point is ``valid`` when it lies in front of both cameras (and within ``max_depth``), its
    reprojection error is below ``max_reprojection`` (normalised units = px / focal) in both
    views, and the angle between its two viewing rays is at least ``min_parallax_deg``.
    """
    a, b = _pair(n1, n2)
    P1, P2 = np.asarray(P1, np.float64), np.asarray(P2, np.float64)
    if P1.shape != (3, 4) or P2.shape != (3, 4):
        raise ValueError(f"P1 and P2 must have shape (3, 4), got {P1.shape} and {P2.shape}")
    n = len(a)
    if n == 0:
        z = np.zeros(0)
        return Triangulation(np.zeros((0, 3)), np.zeros(0, bool), z, z, z)
    A = np.stack(
        [
            a[:, :1] * P1[2] - P1[0],
            a[:, 1:2] * P1[2] - P1[1],
            b[:, :1] * P2[2] - P2[0],
            b[:, 1:2] * P2[2] - P2[1],
        ],
        axis=1,
    )  # (N, 4, 4)
    bad = ~np.all(np.isfinite(A.reshape(n, -1)), axis=1)
    A[bad] = np.eye(4)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        pts = X[:, :3] / X[:, 3:4]
    pts[bad] = np.nan
    Xh = np.concatenate([pts, np.ones((n, 1))], axis=1)
    c1, c2 = Xh @ P1.T, Xh @ P2.T
    with np.errstate(divide="ignore", invalid="ignore"):
        e1 = np.linalg.norm(c1[:, :2] / c1[:, 2:3] - a, axis=1)
        e2 = np.linalg.norm(c2[:, :2] / c2[:, 2:3] - b, axis=1)
    err = np.maximum(e1, e2)
    # camera centres in world: C = -R^T t
    C1 = -P1[:, :3].T @ P1[:, 3]
    C2 = -P2[:, :3].T @ P2[:, 3]
    with np.errstate(invalid="ignore"):
        parallax = _angle(pts - C1, pts - C2)
        valid = (
            np.isfinite(err)
            & (c1[:, 2] > 0)
            & (c2[:, 2] > 0)
            & (c1[:, 2] < max_depth)
            & (c2[:, 2] < max_depth)
            & (err < max_reprojection)
            & (parallax >= np.deg2rad(min_parallax_deg))
        )
    return Triangulation(pts, valid, err, parallax, c1[:, 2].copy())
