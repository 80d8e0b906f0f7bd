"""Camera models: projection round trips, agreement with OpenCV, dict schema."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.camera import (
    EquidistantCamera,
    PinholeCamera,
    RadTanCamera,
    camera_from_dict,
)

TUM_FR2 = [0.231222, -0.784899, -0.003257, -0.000105, 0.917205]
FISHEYE = [-0.013, 0.02, -0.012, 0.0035]  # typical T265 / EuRoC-like equidistant values


def tum_cam() -> RadTanCamera:
    return RadTanCamera(640, 480, 520.908620, 521.007327, 325.141442, 249.701764, TUM_FR2)


def fisheye_cam() -> EquidistantCamera:
    # About 150 degrees diagonal field of view (rays with z = 1 cannot exceed 180).
    return EquidistantCamera(752, 480, 300.2, 300.5, 371.3, 242.8, FISHEYE)


def pinhole_cam() -> PinholeCamera:
    return PinholeCamera(1241, 376, 718.856, 718.856, 607.1928, 185.2157)


def image_grid(cam, step: int = 8) -> np.ndarray:
    u, v = np.meshgrid(
        np.arange(-0.5, cam.width, step, dtype=np.float64),
        np.arange(-0.5, cam.height, step, dtype=np.float64),
    )
    corners = np.array(
        [[-0.5, -0.5], [cam.width - 0.5, -0.5], [-0.5, cam.height - 0.5], [cam.width, cam.height]]
    )
    return np.concatenate([np.stack([u.ravel(), v.ravel()], 1), corners - 0.01])


@pytest.mark.parametrize("make", [tum_cam, fisheye_cam, pinhole_cam])
def test_roundtrip_over_whole_image(make):
    cam = make()
    px = image_grid(cam)
    rays = cam.unproject(px)
    assert rays.shape == (len(px), 3)
    assert np.all(np.isfinite(rays)), "every pixel of the image must be invertible"
    np.testing.assert_allclose(rays[:, 2], 1.0)
    back = cam.project(rays)
    assert np.max(np.abs(back - px)) < 1e-6
    # Scaled rays project to the same pixel.
    back2 = cam.project(rays * np.linspace(0.1, 50, len(rays))[:, None])
    assert np.max(np.abs(back2 - px)) < 1e-6


def test_radtan_matches_opencv():
    cam = tum_cam()
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 500), rng.uniform(-0.4, 0.4, 500), np.ones(500)])
    pts *= rng.uniform(0.5, 5, (500, 1))
    ours = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.distortion)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6)
    # OpenCV's undistortPoints (fixed-point, 5 iterations by default) with more iterations.
    px = image_grid(cam, step=40)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    ref_u = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.distortion, criteria=crit)
    np.testing.assert_allclose(cam.undistort_points(px), ref_u.reshape(-1, 2), atol=1e-5)


def test_fisheye_matches_opencv():
    cam = fisheye_cam()
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-2, 2, 500), rng.uniform(-2, 2, 500), np.ones(500)])
    ours = cam.project(pts)
    ref, _ = cv2.fisheye.projectPoints(
        pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.distortion
    )
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6)
    px = image_grid(cam, step=40)
    ref_u = cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.distortion)
    np.testing.assert_allclose(cam.undistort_points(px), ref_u.reshape(-1, 2), atol=1e-5)


def test_pinhole_is_linear():
    cam = pinhole_cam()
    pts = np.array([[1.0, 2.0, 4.0], [0.0, 0.0, 1.0]])
    px = cam.project(pts)
    np.testing.assert_allclose(px[0], [718.856 / 4 + 607.1928, 718.856 / 2 + 185.2157])
    np.testing.assert_allclose(px[1], [cam.cx, cam.cy])
    assert cam.distortion.shape == (0,)


def test_behind_camera_and_nan_inputs():
    for cam in (tum_cam(), fisheye_cam(), pinhole_cam()):
        px = cam.project(np.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0], [0.1, 0.2, 1.0]]))
        assert np.all(np.isnan(px[:2])) and np.all(np.isfinite(px[2]))
        u = cam.undistort_points(np.array([[np.nan, 1.0], [cam.cx, cam.cy]]))
        assert np.all(np.isnan(u[0]))
        np.testing.assert_allclose(u[1], [0.0, 0.0], atol=1e-12)


def test_fisheye_beyond_90_degrees_is_nan():
    # A T265-like lens sees more than 180 degrees: its corners have no z = 1 ray.
    cam = EquidistantCamera(848, 800, 286.18, 286.39, 416.94, 403.27, FISHEYE)
    u = cam.undistort_points(np.array([[0.0, 0.0], [416.94 + 286.18 * 1.0, 403.27]]))
    assert np.all(np.isnan(u[0]))
    np.testing.assert_allclose(
        cam.project(cam.unproject(u[1:] * 0 + [[703.12, 403.27]])), [[703.12, 403.27]], atol=1e-6
    )


def test_non_invertible_region_gives_nan():
    # Strong barrel distortion folds over beyond r = 1/sqrt(3): far pixels have no inverse.
    cam = RadTanCamera(640, 480, 500, 500, 320, 240, [-1.0, 0.0, 0.0, 0.0, 0.0])
    assert abs(cam.valid_radius - 1 / np.sqrt(3)) < 1e-12
    u = cam.undistort_points(np.array([[320 + 500 * 2.0, 240.0], [330.0, 240.0]]))
    assert np.all(np.isnan(u[0]))
    assert np.all(np.isfinite(u[1]))
    # Points past the fold do not project (they would alias a nearer ray's pixel).
    px = cam.project(np.array([[0.7, 0.0, 1.0], [0.5, 0.0, 1.0]]))
    assert np.all(np.isnan(px[0])) and np.all(np.isfinite(px[1]))
    fe = EquidistantCamera(640, 480, 300, 300, 320, 240, [0.0, 0.0, 0.0, -0.015625])
    theta_max = (1 / (9 * 0.015625)) ** (1 / 8)
    assert abs(fe.valid_radius - np.tan(theta_max)) < 1e-9
    assert np.isnan(fe.project(np.array([[np.tan(theta_max + 0.01), 0, 1]]))).all()
    assert tum_cam().valid_radius == np.inf and pinhole_cam().valid_radius == np.inf
    assert fisheye_cam().valid_radius == np.inf


def test_single_point_and_shape_errors():
    cam = tum_cam()
    assert cam.project(np.array([0.0, 0.0, 1.0])).shape == (1, 2)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        cam.unproject(np.zeros((4, 3)))


@pytest.mark.parametrize("make", [tum_cam, fisheye_cam, pinhole_cam])
def test_dict_roundtrip(make):
    cam = make()
    d = cam.to_dict()
    assert set(d) == {"model", "width", "height", "fx", "fy", "cx", "cy", "distortion"}
    assert all(isinstance(v, float) for v in d["distortion"])
    again = camera_from_dict(d)
    assert again == cam and type(again) is type(cam)


def test_from_dict_models():
    base = {"width": 640, "height": 480, "fx": 500.0, "fy": 500, "cx": 320, "cy": 240}
    assert type(camera_from_dict(base)) is PinholeCamera
    assert type(camera_from_dict({**base, "distortion": [0, 0, 0, 0, 0]})) is PinholeCamera
    rt = camera_from_dict({**base, "model": "pinhole", "distortion": [0.1, 0.01, 0, 0]})
    assert type(rt) is RadTanCamera and rt.distortion.tolist() == [0.1, 0.01, 0, 0, 0]
    fe = camera_from_dict({**base, "model": "fisheye", "distortion": FISHEYE})
    assert type(fe) is EquidistantCamera
    assert camera_from_dict({**base, "width": 640.0}).width == 640


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fx": -1.0}, "positive"),
        ({"fy": 0}, "positive"),
        ({"width": 0}, "width"),
        ({"height": 480.5}, "height"),
        ({"fx": "abc"}, "fx"),
        ({"cx": float("nan")}, "cx"),
        ({"model": "kb8"}, "model"),
        ({"model": 3}, "model"),
        ({"distortion": [0.1, 0.2]}, "0, 4 or 5|k1"),
        ({"distortion": "0.1"}, "distortion"),
        ({"distortion": [0.1, None, 0, 0]}, "distortion"),
        ({"model": "fisheye", "distortion": [0.1, 0, 0, 0, 0]}, "k1, k2, k3, k4"),
        ({"fxx": 1.0}, "unknown"),
    ],
)
def test_from_dict_errors(change, message):
    d = {"model": "pinhole", "width": 640, "height": 480, "fx": 500.0, "fy": 500.0}
    d.update({"cx": 320.0, "cy": 240.0, "distortion": []})
    d.update(change)
    with pytest.raises(ValueError, match=message):
        camera_from_dict(d)


def test_from_dict_missing_key():
    with pytest.raises(ValueError, match=r"missing key\(s\) \['cy'\]"):
        camera_from_dict({"width": 640, "height": 480, "fx": 1.0, "fy": 1.0, "cx": 1.0})
    with pytest.raises(ValueError, match="mapping"):
        camera_from_dict([1, 2, 3])  # type: ignore[arg-type]


def test_scaled_camera_consistent():
    cam = tum_cam()
    half = cam.scaled(0.5)
    assert half.size == (320, 240)
    pts = np.array([[0.1, -0.2, 1.0], [0.3, 0.25, 2.0]])
    # Pixel centres: full-res u maps to (u + 0.5) * s - 0.5 at scale s.
    np.testing.assert_allclose(half.project(pts), (cam.project(pts) + 0.5) * 0.5 - 0.5, atol=1e-9)
    with pytest.raises(ValueError):
        cam.scaled(0)


def test_in_image():
    cam = pinhole_cam()
    px = np.array([[0, 0], [-0.6, 3], [1240.4, 375.4], [1240.6, 10], [np.nan, 1]])
    assert cam.in_image(px).tolist() == [True, False, True, False, False]


@settings(max_examples=40, deadline=None)
@given(
    k1=st.floats(-0.3, 0.3),
    k2=st.floats(-0.1, 0.1),
    p1=st.floats(-0.005, 0.005),
    p2=st.floats(-0.005, 0.005),
    k3=st.floats(-0.05, 0.05),
    seed=st.integers(0, 2**16),
)
def test_radtan_roundtrip_property(k1, k2, p1, p2, k3, seed):
    cam = RadTanCamera(640, 480, 500.0, 505.0, 320.0, 240.0, [k1, k2, p1, p2, k3])
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.55, 0.55, (200, 2))  # radius < 0.8, inside the monotonic region
    pts = np.column_stack([xy, np.ones(200)]) * rng.uniform(0.2, 20, (200, 1))
    px = cam.project(pts)
    np.testing.assert_allclose(cam.undistort_points(px), xy, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    k=st.lists(st.floats(-0.02, 0.02), min_size=4, max_size=4),
    seed=st.integers(0, 2**16),
)
def test_fisheye_roundtrip_property(k, seed):
    cam = EquidistantCamera(640, 480, 300.0, 300.0, 320.0, 240.0, k)
    rng = np.random.default_rng(seed)
    # Up to 55 degrees off axis: theta_d(theta) is monotonic there for these k, so the
    # projection is invertible (beyond the fold the inverse is the other, nearer root).
    ang = rng.uniform(0, 2 * np.pi, 200)
    rad = np.tan(rng.uniform(0, np.radians(55), 200))
    xy = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
    px = cam.project(np.column_stack([xy, np.ones(200)]))
    np.testing.assert_allclose(cam.undistort_points(px), xy, rtol=1e-9, atol=1e-9)
