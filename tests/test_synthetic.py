"""Tests of the textured-room renderer (synthetic): geometry, GT tracks, files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from synthetic import (
    CameraPath,
    SequenceGroundTruth,
    SyntheticConfig,
    SyntheticConfigError,
    SyntheticFileError,
    SyntheticScene,
    gt_tracks,
    render_pair,
    render_sequence,
)
from synthetic.__main__ import main as cli_main
from synthetic.raster import raycast
from synthetic.trajectory_profiles import rotation_ypr

W, H = 160, 120
SMALL = dict(width=W, height=H, texel_size=0.02)  # coarse textures: fast scene builds


def _pose(position, yaw=0.0, pitch=0.0, roll=0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_ypr(np.array([yaw]), np.array([pitch]), np.array([roll]))[0]
    T[:3, 3] = position
    return T


def _project(K: np.ndarray, pose: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Independent pinhole projection of world points (N, 3)."""
    Xc = (X - pose[:3, 3]) @ pose[:3, :3]
    uvw = Xc @ K.T
    return uvw[:, :2] / uvw[:, 2:]


@pytest.fixture(scope="module")
def scene() -> SyntheticScene:
    return SyntheticScene.build(seed=3, width=W, height=H, texel_size=0.02)


@pytest.fixture(scope="module")
def empty_room() -> SyntheticScene:
    """Only the central box: occlusion geometry is known exactly."""
    return SyntheticScene.build(seed=4, width=W, height=H, texel_size=0.02, num_boxes=0)


SEQ_CONFIG = SyntheticConfig(frames=6, profile="handheld", seed=2, **SMALL)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    return render_sequence(tmp_path_factory.mktemp("seq") / "handheld", SEQ_CONFIG)


def _surface_points(scene: SyntheticScene, n: int, seed: int = 0) -> np.ndarray:
    """Random world points on the quads of ``scene`` (away from their edges)."""
    rng = np.random.default_rng(seed)
    planes = scene.planes
    idx = rng.integers(0, len(planes), n)
    st = rng.uniform(0.05, 0.95, (n, 2))
    return planes.origin[idx] + st[:, :1] * planes.u_axis[idx] + st[:, 1:] * planes.v_axis[idx]


def test_closed_room_every_pixel_has_depth(scene):
    for pose in CameraPath("fast", 1, 0.6, 90).poses(np.arange(0, 3, 0.5)):
        image, depth = scene.render(pose)
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        assert np.all(np.isfinite(depth)) and depth.min() > 0.05 and depth.max() < 12.0
        assert image.std() > 20  # textured, not flat


def test_z_buffer_agrees_with_exact_ray_casting(scene):
    """Per-pixel depth test, not painter's order: every pixel shows the nearest quad."""
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2).astype(float)
    for pose in CameraPath("occlusion", 2, 0.4, 15).poses(np.arange(0, 8, 2.0)):
        buf = scene.render_buffers(pose)
        depth, plane = raycast(scene.planes, scene.K, pose, uv)
        assert np.mean(plane == buf.plane_id.reshape(-1)) > 0.999
        assert np.allclose(buf.depth.reshape(-1), depth, rtol=1e-5)


def test_antialiasing_keeps_exact_depth(scene):
    pose = CameraPath("occlusion", 1, 0.4, 15).poses(np.array([2.0]))[0]
    plain = scene.render_buffers(pose)
    smooth = scene.render_buffers(pose, antialias=2)
    assert np.array_equal(plain.inv_depth, smooth.inv_depth)
    assert np.array_equal(plain.plane_id, smooth.plane_id)
    diff = np.abs(plain.image.astype(int) - smooth.image.astype(int))
    assert 0 < diff.mean() < 12  # the same picture, filtered
    with pytest.raises(SyntheticConfigError, match="antialias"):
        scene.render(pose, antialias=9)


def test_points_on_box_faces_reproject_onto_their_gt_tracks(scene, sequence):
    """3-D points sampled on the surfaces, projected with the GT poses, land on the GT
    tracks (in memory and from the files on disk) to < 0.05 px."""
    pose1, pose2 = CameraPath("handheld", 5, 0.3, 20).poses(np.array([1.0, 1.4]))
    X = _surface_points(scene, 4000)
    p1 = _project(scene.K, pose1, X)
    z1 = ((X - pose1[:3, 3]) @ pose1[:3, :3])[:, 2]
    inside = (z1 > 0.1) & np.all((p1 > 1) & (p1 < [W - 2, H - 2]), axis=1)
    seen = inside.copy()
    seen[inside] = np.abs(scene.depth_at(pose1, p1[inside]) - z1[inside]) < 1e-6 * z1[inside]
    assert seen.sum() > 100
    expected = _project(scene.K, pose2, X[seen])
    got, visible = scene.gt_tracks(p1[seen], pose1, pose2)
    assert visible.mean() > 0.5
    err = np.linalg.norm(got[visible] - expected[visible], axis=1)
    assert err.max() < 0.05

    # the same through the rendered depth maps on disk
    gt = SequenceGroundTruth(sequence)
    X = _surface_points(SyntheticScene.from_config(SEQ_CONFIG), 20000, seed=1)
    p_t = _project(gt.K, gt.poses[0], X)
    zt = ((X - gt.poses[0][:3, 3]) @ gt.poses[0][:3, :3])[:, 2]
    ok = (zt > 0.1) & np.all((p_t > 2) & (p_t < [W - 3, H - 3]), axis=1)
    ok[ok] = (
        np.abs(
            gt.depth(0)[np.rint(p_t[ok, 1]).astype(int), np.rint(p_t[ok, 0]).astype(int)] - zt[ok]
        )
        < 1e-3
    )
    got, visible = gt.gt_tracks(p_t[ok], t=0, k=5)
    expected = _project(gt.K, gt.poses[5], X[ok])
    assert visible.sum() > 50
    err = np.linalg.norm(got[visible] - expected[visible], axis=1)
    assert np.median(err) < 0.01 and np.quantile(err, 0.98) < 0.05


def test_point_behind_the_central_box_is_occluded(empty_room):
    scene = empty_room
    wall_point = np.array([[0.0, 0.9, 4.0]])  # low on the front wall, behind the box
    clear = np.array([[2.6, 0.3, 4.0]])
    pose1 = _pose([2.0, 0.0, -2.0], yaw=np.arctan2(-2.0, 6.0))  # sees the wall point
    pose2 = _pose([0.0, 0.0, -2.0])  # the central box is in the way
    pts = _project(scene.K, pose1, np.concatenate([wall_point, clear]))
    assert np.allclose(scene.depth_at(pose1, pts), [6.0, 6.0], rtol=0.02, atol=0.4)
    pos2, visible = scene.gt_tracks(pts, pose1, pose2)
    _, hit = raycast(scene.planes, scene.K, pose2, pos2)
    assert [scene.planes.kind[i] for i in hit] == ["box", "wall"]
    assert visible.tolist() == [False, True]
    assert np.allclose(
        pos2, _project(scene.K, pose2, np.concatenate([wall_point, clear])), atol=1e-3
    )
    # the same decision from rendered depth maps
    _, d1 = scene.render(pose1)
    _, d2 = scene.render(pose2)
    _, vis_maps = gt_tracks(pts, d1, pose1, pose2, scene.K, d2)
    assert vis_maps.tolist() == [False, True]


def test_out_of_view_is_not_visible(empty_room):
    pose1 = _pose([1.9, 0.0, 0.0])
    pose2 = _pose([1.9, 0.0, 0.0], yaw=np.pi)  # turned around
    pts = np.array([[80.0, 60.0], [10.0, 10.0]])
    _, visible = empty_room.gt_tracks(pts, pose1, pose2)
    assert not visible.any()


def test_rendered_pixel_matches_the_texture_and_the_plane_depth(empty_room):
    scene = empty_room
    pose = _pose([1.0, 0.3, 3.0])  # 1 m in front of the front wall (z = 4), facing it
    image, depth = scene.render(pose)
    K = scene.K
    wall = [i for i, k in enumerate(scene.planes.kind) if k == "wall"]
    rng = np.random.default_rng(1)
    checked = 0
    for u, v in rng.uniform([10, 10], [W - 10, H - 10], (40, 2)).round():
        ray = np.linalg.inv(K) @ [u, v, 1.0]
        X = pose[:3, 3] + ray * 1.0  # camera axes = world axes here; depth 1 m
        assert depth[int(v), int(u)] == pytest.approx(1.0, abs=1e-5)
        for i in wall:
            o, U, V = scene.planes.origin[i], scene.planes.u_axis[i], scene.planes.v_axis[i]
            if abs((X - o) @ np.cross(U, V)) > 1e-6:
                continue
            s = (X - o) @ U / (U @ U)
            t = (X - o) @ V / (V @ V)
            if not (0.02 < s < 0.98 and 0.02 < t < 0.98):
                continue
            tex = scene.planes.textures[i][0].astype(np.float64)
            th, tw = tex.shape[:2]
            a, b = s * tw - 0.5, t * th - 0.5
            a0, b0 = int(np.floor(a)), int(np.floor(b))
            fa, fb = a - a0, b - b0
            ref = (
                (1 - fa) * (1 - fb) * tex[b0, a0]
                + fa * (1 - fb) * tex[b0, a0 + 1]
                + (1 - fa) * fb * tex[b0 + 1, a0]
                + fa * fb * tex[b0 + 1, a0 + 1]
            )
            assert np.abs(image[int(v), int(u)].astype(np.float64) - ref).max() <= 2.0
            checked += 1
    assert checked > 30


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    cfg = SyntheticConfig(frames=3, seed=7, profile="fast", **SMALL)
    a = render_sequence(tmp_path / "a", cfg)
    b = render_sequence(tmp_path / "b", cfg)
    c = render_sequence(tmp_path / "c", SyntheticConfig(frames=3, seed=8, profile="fast", **SMALL))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) >= 10
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    frame = sorted((a / "rgb").iterdir())[1].name
    assert (a / "rgb" / frame).read_bytes() != (c / "rgb" / frame).read_bytes()


def test_sequence_reads_back_through_open_sequence(sequence):
    try:
        from vo_front.sequences import open_sequence
    except ImportError:
        pytest.skip("readers not available")
    seq = open_sequence(sequence)
    gt = SequenceGroundTruth(sequence)
    assert len(seq) == 6 == len(gt)
    assert np.allclose(seq.camera.K, gt.K) and (seq.camera.width, seq.camera.height) == (W, H)
    for i, frame in enumerate(seq):
        assert frame.gt_pose is not None
        assert np.allclose(frame.gt_pose, gt.poses[i], atol=1e-6)
        assert frame.image.shape == (H, W) and frame.image.dtype == np.uint8
    assert seq.read(0, color=True).image.shape == (H, W, 3)


def test_files_on_disk(sequence):
    lines = [ln for ln in (sequence / "rgb.txt").read_text().splitlines() if ln[0] != "#"]
    assert len(lines) == 6 and lines[1].split() == ["0.033333", "rgb/0.033333.png"]
    depth = cv2.imread(str(sequence / "depth" / "0.033333.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (H, W) and depth.min() > 0
    gt_lines = [
        ln for ln in (sequence / "groundtruth.txt").read_text().splitlines() if ln[0] != "#"
    ]
    assert len(gt_lines) == 6 and len(gt_lines[0].split()) == 8


def test_render_sequence_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SyntheticFileError, match="not empty"):
        render_sequence(tmp_path, SyntheticConfig(frames=1, **SMALL))


def test_profiles_behave():
    t = np.arange(0, 10, 1 / 30)
    still = CameraPath("stationary", 0, 0.3, 20, 12).poses(t)
    steps = np.linalg.norm(np.diff(still[:, :3, 3], axis=0), axis=1)
    rot = np.abs(np.diff(still[:, :3, :3], axis=0)).max(axis=(1, 2))
    assert np.sum((steps == 0) & (rot == 0)) > 20  # exactly still spells
    assert steps.max() > 0.005  # and moving ones
    pure = CameraPath("rotation", 0, 0.0, 30).poses(t)
    assert np.ptp(pure[:, :3, 3], axis=0).max() == 0.0
    fwd = CameraPath("forward", 0, 1.0, 4).poses(t)
    motion = np.diff(fwd[:, :3, 3], axis=0)
    along = np.einsum("ni,ni->n", motion, fwd[:-1, :3, 2]) / np.linalg.norm(motion, axis=1)
    assert np.median(along) > 0.95  # moving along the optical axis
    for name in ("handheld", "fast", "forward", "occlusion"):
        P = CameraPath(name, 1, 0.5, 30).poses(t)
        xz = P[:, [0, 2], 3]
        assert np.abs(xz).max() < 2.5 and np.hypot(*xz.T).min() > 0.9  # clear of the boxes


def test_bad_settings_raise_clear_errors(tmp_path):
    with pytest.raises(SyntheticConfigError, match="profile"):
        SyntheticConfig(profile="nope").validate()
    with pytest.raises(SyntheticConfigError, match="frames"):
        SyntheticConfig(frames=0).validate()
    with pytest.raises(SyntheticFileError, match="does not exist"):
        SyntheticScene.build(textures=tmp_path / "missing", **SMALL)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SyntheticFileError, match="no images"):
        SyntheticScene.build(textures=tmp_path / "empty", **SMALL)


def test_bad_arrays_raise_clear_errors(empty_room):
    pose = _pose([1.9, 0.0, 0.0])
    with pytest.raises(SyntheticConfigError, match="points must have shape"):
        empty_room.gt_tracks(np.zeros((4, 3)), pose, pose)
    with pytest.raises(SyntheticConfigError, match="4x4"):
        empty_room.render(np.eye(3))
    with pytest.raises(SyntheticConfigError, match="depth2"):
        gt_tracks(np.zeros((2, 2)), np.ones((H, W)), pose, pose, empty_room.K, np.ones((4, 4)))
    with pytest.raises(SyntheticConfigError, match="width"):
        SyntheticScene.build(width=0)


def test_cli_renders_and_reports(tmp_path, capsys):
    assert (
        cli_main(
            [
                "--out",
                str(tmp_path / "s"),
                "--frames",
                "2",
                "--width",
                "64",
                "--height",
                "48",
                "--profile",
                "rotation",
                "--texel-size",
                "0.02",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "wrote 2 frames" in out and "path length 0.00 m" in out
    assert len(list((tmp_path / "s" / "rgb").glob("*.png"))) == 2
    assert cli_main(["--out", str(tmp_path / "t"), "--textures", str(tmp_path / "nope")]) == 2
    assert "textures folder" in capsys.readouterr().err


def test_photo_textures(shared_data, tmp_path):
    photos = shared_data / "photos" / "bsds_train"
    if not photos.is_dir():
        pytest.skip(f"{photos} not found")
    kw = {**SMALL, "texel_size": 0.01}
    scene = SyntheticScene.build(seed=0, textures=photos, num_boxes=2, **kw)
    image, depth = scene.render(_pose([1.9, 0.0, 0.0]))
    assert image.std() > 20 and np.all(np.isfinite(depth))


def test_render_pair_is_deterministic_with_exact_tracks():
    kw = dict(width=128, height=96, pairs_per_scene=1000, texel_size=0.02)
    a = render_pair(5, **kw)
    b = render_pair(5, **kw)
    c = render_pair(6, **kw)
    assert a.image1.shape == (96, 128) and a.image1.dtype == np.uint8
    assert np.array_equal(a.image1, b.image1) and np.array_equal(a.image2, b.image2)
    assert not np.array_equal(a.image1, c.image1)
    grid = np.stack(np.meshgrid(np.arange(4, 128, 8), np.arange(4, 96, 8)), -1).reshape(-1, 2)
    p2, vis = a.tracks(grid.astype(np.float32))
    assert p2.shape == (len(grid), 2) and 0.1 < vis.mean() <= 1.0
    # visible points carry the same depth-consistent geometry as the depth maps
    _, vis_maps = gt_tracks(grid, a.depth1, a.pose1, a.pose2, a.K, a.depth2)
    assert (vis == vis_maps).mean() > 0.95


def test_klt_agrees_with_the_gt_tracks(sequence):
    """End to end: images, poses and depth maps agree (LK flow lands on the GT tracks)."""
    gt = SequenceGroundTruth(sequence)
    frames = sorted((sequence / "rgb").glob("*.png"))
    a = cv2.imread(str(frames[2]), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(frames[3]), cv2.IMREAD_GRAYSCALE)
    p = cv2.goodFeaturesToTrack(a, 200, 0.01, 5).reshape(-1, 2)
    q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(15, 15), maxLevel=2)
    g, vis = gt.gt_tracks(p, t=2, k=1)
    ok = (st.ravel() == 1) & vis
    assert ok.sum() > 50
    err = np.linalg.norm(q[ok] - g[ok], axis=1)
    assert np.median(err) < 0.3


def test_textures_from_several_folders(tmp_path):
    rng = np.random.default_rng(0)
    folders = [tmp_path / "a", tmp_path / "b"]
    for k, folder in enumerate(folders):
        folder.mkdir()
        for j in range(2):
            img = cv2.resize(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8), (64, 48))
            cv2.imwrite(str(folder / f"{k}{j}.png"), img)
    (folders[1] / "notes.txt").write_text("not an image")
    scene = SyntheticScene.build(seed=1, textures=folders, num_boxes=1, **SMALL)
    image, depth = scene.render(_pose([1.9, 0.0, 0.0]))
    assert image.std() > 10 and np.all(np.isfinite(depth))
    with pytest.raises(SyntheticFileError, match="does not exist"):
        SyntheticScene.build(textures=[folders[0], tmp_path / "missing"], **SMALL)
