"""Essential matrix, pose recovery, triangulation and rotation fits on synthetic views."""

import cv2
import numpy as np
import pytest

from geometry import epipolar

F = 500.0  # focal used to express pixel noise in normalised units


def rot_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    # the rotation vector's norm: arccos of the trace loses ~1e-6 deg near zero
    return float(np.rad2deg(np.linalg.norm(cv2.Rodrigues(Ra.T @ Rb)[0])))


def two_views(seed=0, n=300, noise_px=0.5, outliers=0, t=(0.4, 0.1, 0.2), w=(0.02, 0.05, -0.03)):
    rng = np.random.default_rng(seed)
    X = rng.uniform([-3, -2, 4], [3, 2, 8], (n, 3))
    R = cv2.Rodrigues(np.array(w, float))[0]
    t = np.array(t, float)
    X2 = X @ R.T + t
    n1 = X[:, :2] / X[:, 2:] + rng.normal(0, noise_px / F, (n, 2))
    n2 = X2[:, :2] / X2[:, 2:] + rng.normal(0, noise_px / F, (n, 2))
    bad = np.zeros(n, bool)
    if outliers:
        bad[:outliers] = True
        shift = rng.uniform(15, 60, (outliers, 2)) * rng.choice([-1, 1], (outliers, 2)) / F
        n2[:outliers] += shift
    return X, R, t, n1, n2, bad


def test_essential_and_recover_pose_accuracy():
    # 500 points, 0.5 px noise, 10 % gross outliers, baseline ~1/6 of the depth. Single draws
    # scatter around the noise limit (the optimum started from the truth reaches ~0.05-0.15
    # deg), so the bound is on the median of five scenes, with a looser bound on each.
    r_errs, t_errs = [], []
    for seed in range(5):
        _, R, t, n1, n2, bad = two_views(seed=seed, n=500, outliers=50, t=(0.8, 0.2, 0.3))
        ess = epipolar.estimate_essential(n1, n2, threshold_px=1.0, focal_px=F)
        assert ess.success and ess.E.shape == (3, 3)
        rel = epipolar.recover_pose(ess.E, n1, n2, ess.inliers)
        assert rel.success
        assert np.isclose(np.linalg.norm(rel.t), 1.0)
        r_errs.append(rot_deg(rel.R, R))
        t_errs.append(np.rad2deg(np.arccos(np.clip(rel.t @ t / np.linalg.norm(t), -1, 1))))
        # injected outliers (15-60 px off) are flagged, almost all good points kept
        assert not rel.inliers[bad].any()
        assert not ess.inliers[bad].any()
        assert rel.inliers[~bad].mean() > 0.9
    assert np.median(r_errs) < 0.1 and max(r_errs) < 0.2
    assert np.median(t_errs) < 0.5 and max(t_errs) < 1.0


def test_refinement_beats_plain_magsac():
    _, R, _, n1, n2, _ = two_views(seed=3, n=300, outliers=30)
    ess = epipolar.estimate_essential(n1, n2, threshold_px=1.0, focal_px=F)
    raw = epipolar.recover_pose(ess.E, n1, n2, ess.inliers, refine=False)
    ref = epipolar.recover_pose(ess.E, n1, n2, ess.inliers)
    assert rot_deg(ref.R, R) <= rot_deg(raw.R, R) + 1e-3


def test_adaptive_threshold_sheds_slightly_off_tracks():
    # accurate tracks (0.2 px) with 40 of 300 off by 1-2 px: a fixed 2 px threshold keeps them
    # all, the adaptive one (3 robust sigmas) drops about half and the rotation does not suffer
    fixed, adaptive = [], []
    for seed in range(6):
        _, R, _, n1, n2, _ = two_views(seed=seed, noise_px=0.2, outliers=20, t=(0.3, 0.05, 0.1))
        rng = np.random.default_rng(seed + 100)
        d = rng.normal(size=(40, 2))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        n2[20:60] += d * rng.uniform(1.0, 2.0, (40, 1)) / F
        ess = epipolar.estimate_essential(n1, n2, 1.0, F)
        a = epipolar.recover_pose(ess.E, n1, n2, ess.inliers, inlier_threshold=2.0 / F)
        b = epipolar.recover_pose(
            ess.E, n1, n2, ess.inliers, inlier_threshold=2.0 / F, adaptive=True
        )
        assert b.inliers[20:60].sum() < 0.7 * a.inliers[20:60].sum()
        assert b.inliers[60:].mean() > 0.9
        fixed.append(rot_deg(a.R, R))
        adaptive.append(rot_deg(b.R, R))
    assert np.mean(adaptive) <= np.mean(fixed)


def test_triangulation_recovers_points():
    X, R, t, n1, n2, _ = two_views(noise_px=0.0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    tri = epipolar.triangulate(np.eye(4)[:3], T[:3], n1, n2)
    assert tri.valid.all()
    np.testing.assert_allclose(tri.points, X, atol=1e-6)
    # with noise: depth error small, points behind a camera are rejected
    X, R, t, n1, n2, _ = two_views(noise_px=0.5, seed=1)
    T[:3, :3], T[:3, 3] = R, t
    tri = epipolar.triangulate(np.eye(4)[:3], T[:3], n1, n2, max_reprojection=2.0 / F)
    rel_err = np.linalg.norm(tri.points - X, axis=1) / np.linalg.norm(X, axis=1)
    assert tri.valid.mean() > 0.9
    assert np.median(rel_err[tri.valid]) < 0.02
    behind = epipolar.triangulate(np.eye(4)[:3], T[:3], n1, n2 + np.array([0.5, 0.0]))
    assert behind.valid.mean() < 0.1


def test_parallax_check_rejects_low_parallax_points():
    X, R, t, n1, n2, _ = two_views(noise_px=0.0, t=(0.01, 0.0, 0.0))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    tri = epipolar.triangulate(np.eye(4)[:3], T[:3], n1, n2, min_parallax_deg=1.0)
    assert np.rad2deg(tri.parallax).max() < 1.0
    assert not tri.valid.any()


def test_pure_rotation_fit_and_parallax():
    _, R, _, n1, n2, _ = two_views(noise_px=0.0, t=(0, 0, 0))
    fit = epipolar.fit_rotation(n1, n2)
    assert rot_deg(fit.R, R) < 1e-6
    assert fit.residual.max() < 1e-9
    assert epipolar.parallax_angles(R, n1, n2).max() < 1e-9
    assert epipolar.rotation_compensated_flow(R, n1, n2).max() < 1e-9
    # with translation the rotation-only residual is clearly larger
    _, R, _, n1, n2, _ = two_views(noise_px=0.0)
    assert np.median(epipolar.fit_rotation(n1, n2).residual) * F > 3.0


def test_degenerate_inputs_fail_cleanly():
    z = np.zeros((10, 2))
    res = epipolar.estimate_essential(z, z)
    assert not res.success and "identical" in res.message
    assert res.inliers.shape == (10,) and not res.inliers.any()
    res = epipolar.estimate_essential(np.ones((4, 2)), np.ones((4, 2)))
    assert not res.success
    nan = np.full((20, 2), np.nan)
    assert not epipolar.estimate_essential(nan, nan).success
    rel = epipolar.recover_pose(np.zeros((3, 3)), np.ones((8, 2)), np.ones((8, 2)))
    assert not rel.success
    tri = epipolar.triangulate(np.eye(4)[:3], np.eye(4)[:3], np.zeros((0, 2)), np.zeros((0, 2)))
    assert tri.points.shape == (0, 3)


def test_bad_shapes_raise_value_error():
    with pytest.raises(ValueError, match="n1 must have shape"):
        epipolar.estimate_essential(np.zeros((10, 3)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="same length"):
        epipolar.estimate_essential(np.zeros((10, 2)), np.zeros((9, 2)))
    with pytest.raises(ValueError, match="E must have shape"):
        epipolar.recover_pose(np.zeros((3, 4)), np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="P1 and P2"):
        epipolar.triangulate(np.eye(4), np.eye(4)[:3], np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="threshold_px"):
        epipolar.estimate_essential(np.zeros((10, 2)), np.zeros((10, 2)), threshold_px=0)


def test_sampson_jacobian_matches_numeric():
    _, R, t, n1, n2, _ = two_views(seed=4, n=60, outliers=5)
    t = t / np.linalg.norm(t)
    x1 = np.concatenate([n1, np.ones((60, 1))], axis=1)
    x2 = np.concatenate([n2, np.ones((60, 1))], axis=1)

    def error_at(d: np.ndarray) -> np.ndarray:  # residuals after one of refine_pose's steps
        return epipolar.sampson_error(
            epipolar.essential_from_pose(*epipolar._pose_step(R, t, d)), n1, n2
        )

    r, J = epipolar.sampson_jacobian(R, t, x1, x2)
    np.testing.assert_allclose(r, error_at(np.zeros(5)), rtol=1e-12, atol=1e-15)
    eps = 1e-6
    numeric = np.stack([(error_at(d) - error_at(-d)) / (2 * eps) for d in np.eye(5) * eps], 1)
    assert np.abs(numeric).max() > 0.1  # the derivatives are not all ~0
    np.testing.assert_allclose(J, numeric, rtol=1e-5, atol=1e-8 * np.abs(numeric).max())


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def test_best_relative_pose_leaves_a_local_minimum_for_the_better_fit():
    # a small baseline (~1 deg of parallax) with 0.1 px noise: the truth fits to ~0.1 px
    _, R, t, n1, n2, _ = two_views(seed=3, noise_px=0.1, t=(0.08, 0.01, 0.02))
    t_true = _unit(t)
    # a wrong model of the kind RANSAC returns there: translation 60 deg off, rotation 3 deg
    R_bad = cv2.Rodrigues(np.array([0.0, 0.05, 0.0]))[0] @ R
    t_bad = _unit(cv2.Rodrigues(np.array([0.0, 0.0, np.pi / 3]))[0] @ t_true)
    wrong = epipolar.RelativePose(True, R_bad, t_bad, np.ones(len(n1), bool))
    thr = 2.0 / F
    assert epipolar.median_sampson(R_bad, t_bad, n1, n2) > 5 * epipolar.median_sampson(
        R, t_true, n1, n2
    )
    rotation = epipolar.fit_rotation(n1, n2).R
    for kw in ({"rotation": rotation}, {"starts": [("near the truth", R, _unit(t_true + 0.1))]}):
        best, source = epipolar.best_relative_pose(wrong, n1, n2, thr, **kw)
        assert source != "ransac"
        assert rot_deg(best.R, R) < 0.2
        assert np.degrees(np.arccos(min(1.0, abs(best.t @ t_true)))) < 5.0


def test_best_relative_pose_keeps_a_good_ransac_pose():
    _, R, t, n1, n2, _ = two_views(seed=4, noise_px=0.3)
    ess = epipolar.estimate_essential(n1, n2, threshold_px=1.0, focal_px=F)
    rel = epipolar.recover_pose(ess.E, n1, n2, ess.inliers, inlier_threshold=2.0 / F)
    bad_start = ("bad", cv2.Rodrigues(np.array([0.0, 0.2, 0.0]))[0], _unit([0.0, 1.0, 0.0]))
    best, source = epipolar.best_relative_pose(
        rel, n1, n2, 2.0 / F, starts=[bad_start], rotation=epipolar.fit_rotation(n1, n2).R
    )
    assert source == "ransac" and best is rel  # nothing fits decisively better


def test_best_relative_pose_takes_the_better_of_ransac_and_the_incumbent():
    # ~1 deg of parallax: a wrong pose in a local minimum (translation 60 deg off) against
    # one near the truth, as RANSAC's pose or as the previous frame's (the incumbent)
    _, R, t, n1, n2, _ = two_views(seed=3, noise_px=0.1, t=(0.08, 0.01, 0.02))
    thr = 2.0 / F
    R_bad = cv2.Rodrigues(np.array([0.0, 0.02, 0.0]))[0] @ R
    t_bad = _unit(cv2.Rodrigues(np.array([0.0, 0.0, np.pi / 3]))[0] @ t)
    ess = epipolar.estimate_essential(n1, n2, threshold_px=1.0, focal_px=F)
    good = epipolar.recover_pose(ess.E, n1, n2, ess.inliers, inlier_threshold=thr)
    none = np.zeros(len(n1), bool)
    wrong = epipolar.best_relative_pose(
        epipolar.RelativePose(False, np.eye(3), t_bad, none, "no RANSAC pose"),
        n1,
        n2,
        thr,
        incumbent=("wrong", R_bad, t_bad),
    )[0]
    assert rot_deg(wrong.R, R) > 0.5  # refined, it stays in its local minimum
    near_truth = ("previous", R, _unit(t + 0.02))
    best, source = epipolar.best_relative_pose(wrong, n1, n2, thr, incumbent=near_truth)
    assert source == "previous" and rot_deg(best.R, R) < 0.2
    best, source = epipolar.best_relative_pose(
        good, n1, n2, thr, incumbent=("previous", R_bad, t_bad)
    )
    assert source == "ransac" and best is good
