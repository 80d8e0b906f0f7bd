"""Sequence readers on tiny generated data for every layout, every bad input, real data."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from geometry.camera import PinholeCamera, RadTanCamera
from geometry.so3 import exp_so3, make_pose, matrix_to_quat
from geometry.trajectory import Trajectory, write_kitti, write_tum
from vo_front.errors import CalibrationError, GroundTruthError, SequenceError, VoFrontError
from vo_front.sequences import (
    TUM_CAMERAS,
    Frame,
    detect_layout,
    load_camera_yaml,
    open_sequence,
    write_camera_yaml,
)

W, H = 48, 32
CAM = PinholeCamera(W, H, 40.0, 41.0, 23.5, 15.5)


def texture(i: int, w: int = W, h: int = H, channels: int = 3) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = rng.integers(0, 256, (h, w, channels), dtype=np.uint8)
    return img[:, :, 0] if channels == 1 else img


def poses(n: int) -> np.ndarray:
    t = np.linspace(0, 1, n)
    rot = exp_so3(np.column_stack([0.1 * t, 0.2 * t, -0.1 * t]))
    return make_pose(rot, np.column_stack([t, 0.5 * t, 2 * t]))


def write_images(folder: Path, names: list[str], w: int = W, h: int = H) -> list[np.ndarray]:
    folder.mkdir(parents=True, exist_ok=True)
    imgs = []
    for i, name in enumerate(names):
        img = texture(i, w, h)
        assert cv2.imwrite(str(folder / name), img)
        imgs.append(img)
    return imgs


def make_folder(root: Path, n: int = 5, camera=CAM) -> list[np.ndarray]:
    imgs = write_images(root, [f"frame{i}.png" for i in range(n)])
    write_camera_yaml(root / "camera.yaml", camera)
    return imgs


def grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


# --- plain folder ------------------------------------------------------------------------
def test_folder_natural_sort_lazy_frames(tmp_path):
    names = ["img10.png", "img2.png", "img1.png", "img3.jpg"]
    imgs = write_images(tmp_path, names)
    write_camera_yaml(tmp_path / "camera.yaml", CAM)
    (tmp_path / "notes.md").write_text("not an image")
    seq = open_sequence(tmp_path)
    assert detect_layout(tmp_path) == "folder" and seq.layout == "folder"
    assert len(seq) == 4 and seq.name == tmp_path.name and seq.camera == CAM
    assert [seq.frame_path(i).name for i in range(4)] == [
        "img1.png",
        "img2.png",
        "img3.jpg",
        "img10.png",
    ]
    assert seq.ground_truth is None
    np.testing.assert_array_equal(seq.timestamps, [0, 1, 2, 3])
    frames = list(seq)
    assert all(isinstance(f, Frame) for f in frames)
    f = frames[0]
    assert f.index == 0 and f.image.dtype == np.uint8 and f.image.shape == (H, W)
    assert f.gt_pose is None and f.path == tmp_path / "img1.png"
    np.testing.assert_array_equal(f.image, grey(imgs[2]))
    np.testing.assert_array_equal(seq.read(3).image, grey(imgs[0]))
    colour = seq.read(0, color=True).image
    assert colour.shape == (H, W, 3)
    np.testing.assert_array_equal(colour, imgs[2])
    assert seq[-1].index == 3
    with pytest.raises(IndexError):
        seq.read(4)


def test_folder_times_and_tum_groundtruth(tmp_path):
    make_folder(tmp_path, 5)
    ts = 100.0 + 0.1 * np.arange(5)
    (tmp_path / "times.txt").write_text("\n".join(f"{t:.6f}" for t in ts) + "\n")
    # Ground truth at 100 Hz, offset 3 ms from the frames.
    gt_ts = 99.9 + 0.01 * np.arange(80) + 0.003
    gt_poses = np.repeat(poses(1), 80, axis=0)
    gt_poses[:, :3, 3] = np.column_stack([gt_ts, np.zeros(80), np.zeros(80)])
    write_tum(tmp_path / "groundtruth.txt", Trajectory(gt_ts, gt_poses))
    seq = open_sequence(tmp_path)
    np.testing.assert_allclose(seq.timestamps, ts)
    assert isinstance(seq.ground_truth, Trajectory) and len(seq.ground_truth) == 5
    np.testing.assert_allclose(seq.ground_truth.timestamps, ts)
    # Nearest pose: x equals its own timestamp, 3 ms after the frame.
    np.testing.assert_allclose(seq.ground_truth.positions[:, 0], ts + 0.003, atol=1e-6)
    np.testing.assert_allclose(seq.read(2).gt_pose, seq.ground_truth.poses[2])
    # Tighter tolerance than the offset: not covered.
    with pytest.raises(GroundTruthError, match=r"5 of 5 frames .* within 0\.001 s"):
        open_sequence(tmp_path, gt_max_dt=0.001)
    assert open_sequence(tmp_path, gt_max_dt=0.001, gt_mode="ignore").ground_truth is None


def test_folder_kitti_poses(tmp_path):
    make_folder(tmp_path, 4)
    write_kitti(tmp_path / "poses.txt", Trajectory(np.arange(4.0), poses(4)))
    seq = open_sequence(tmp_path)
    np.testing.assert_allclose(seq.ground_truth.poses, poses(4), atol=1e-8)
    np.testing.assert_allclose(seq.read(3).gt_pose, poses(4)[3], atol=1e-8)


def test_folder_groundtruth_without_times_one_per_image(tmp_path):
    make_folder(tmp_path, 3)
    write_tum(tmp_path / "groundtruth.txt", Trajectory([5.0, 5.5, 6.0], poses(3)))
    seq = open_sequence(tmp_path)
    np.testing.assert_allclose(seq.timestamps, [5.0, 5.5, 6.0])
    assert len(seq.ground_truth) == 3


def test_image_conversions(tmp_path):
    rgb = texture(1)
    cv2.imwrite(str(tmp_path / "a.png"), rgb)
    img16 = (np.arange(W * H, dtype=np.uint32).reshape(H, W) * 40).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "b.png"), img16)
    bgra = np.dstack([texture(2), np.full((H, W), 7, np.uint8)])
    cv2.imwrite(str(tmp_path / "c.png"), bgra)
    cv2.imwrite(str(tmp_path / "d.png"), texture(3, channels=1))
    write_camera_yaml(tmp_path / "camera.yaml", CAM)
    seq = open_sequence(tmp_path)
    a, b, c, d = (seq.read(i).image for i in range(4))
    for im in (a, b, c, d):
        assert im.dtype == np.uint8 and im.shape == (H, W)
    np.testing.assert_array_equal(a, grey(rgb))
    np.testing.assert_array_equal(b, np.round(img16 / 257.0).astype(np.uint8))
    np.testing.assert_array_equal(c, grey(bgra[:, :, :3]))
    np.testing.assert_array_equal(d, texture(3, channels=1))
    assert seq.read(1, color=True).image.shape == (H, W, 3)
    assert seq.read(2, color=True).image.shape == (H, W, 3)


# --- TUM RGB-D ---------------------------------------------------------------------------
def make_tum(root: Path, n: int = 6, gt_range: tuple[float, float] | None = None) -> np.ndarray:
    ts = 1311868169.0 + 0.1 * np.arange(n)
    names = [f"{t:.6f}.png" for t in ts]
    write_images(root / "rgb", names, 640, 480)
    lines = ["# color images", "# timestamp filename"]
    lines += [f"{t:.6f} rgb/{name}" for t, name in zip(ts, names, strict=True)]
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    lo, hi = gt_range or (ts[0] - 0.05, ts[-1] + 0.05)
    gt_ts = np.arange(lo, hi, 1 / 300)
    P = np.repeat(np.eye(4)[None], len(gt_ts), axis=0)
    P[:, 0, 3] = gt_ts - ts[0]
    # Flip the quaternion sign half-way, as the real TUM files do.
    q = matrix_to_quat(P[:, :3, :3])
    q[len(q) // 2 :] *= -1
    rows = [
        f"{t:.4f} {x:.4f} 0 0 {a:.4f} {b:.4f} {c:.4f} {w:.4f}"
        for t, x, (a, b, c, w) in zip(gt_ts, P[:, 0, 3], q, strict=True)
    ]
    (root / "groundtruth.txt").write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows))
    return ts


def test_tum_published_camera_by_name(tmp_path):
    root = tmp_path / "rgbd_dataset_freiburg1_xyz"
    ts = make_tum(root)
    seq = open_sequence(root)
    assert seq.layout == "tum" and len(seq) == 6
    assert seq.camera == TUM_CAMERAS[1]
    np.testing.assert_allclose(seq.timestamps, ts)
    np.testing.assert_allclose(seq.ground_truth.positions[:, 0], ts - ts[0], atol=3e-3)
    np.testing.assert_allclose(seq.ground_truth.rotations, np.eye(3)[None].repeat(6, 0))
    assert seq.read(5).path == root / "rgb" / f"{ts[5]:.6f}.png"


def test_tum_camera_yaml_overrides_and_unknown_name(tmp_path):
    root = tmp_path / "my_recording"
    make_tum(root)
    with pytest.raises(CalibrationError, match="freiburg1/2/3"):
        open_sequence(root)
    cam = RadTanCamera(640, 480, 500, 500, 320, 240, [0.1, -0.2, 0, 0, 0.05])
    write_camera_yaml(root / "camera.yaml", cam)
    assert open_sequence(root).camera == cam


def test_tum_groundtruth_coverage(tmp_path):
    root = tmp_path / "fr2_partial"
    ts = make_tum(root, 8, gt_range=(1311868169.25, 1311868169.55))
    with pytest.raises(
        GroundTruthError, match=r"does not cover the frames: 5 of 8 .*gt_mode='trim'"
    ):
        open_sequence(root)
    trimmed = open_sequence(root, gt_mode="trim")
    np.testing.assert_allclose(trimmed.timestamps, ts[3:6])
    assert len(trimmed.ground_truth) == 3 and trimmed.read(0).index == 0
    assert trimmed.read(0).path.name == f"{ts[3]:.6f}.png"
    assert open_sequence(root, gt_mode="ignore").ground_truth is None


def test_tum_index_errors(tmp_path):
    root = tmp_path / "freiburg2_x"
    make_tum(root, 4)
    text = (root / "rgb.txt").read_text().splitlines()
    (root / "rgb.txt").write_text("\n".join([*text[:3], text[4], text[3], *text[5:]]))
    with pytest.raises(SequenceError, match=r"rgb\.txt: line 5: .* is before the previous"):
        open_sequence(root)
    (root / "rgb.txt").write_text("\n".join([*text[:3], text[3], *text[3:]]))
    with pytest.raises(SequenceError, match=r"line 5: .* duplicates"):
        open_sequence(root)
    (root / "rgb.txt").write_text("\n".join([*text, "1311868170.0 rgb/missing.png"]))
    with pytest.raises(SequenceError, match=r"rgb\.txt:7: image .*missing\.png does not exist"):
        open_sequence(root)
    (root / "rgb.txt").write_text("\n".join([*text, "abc rgb/x.png"]))
    with pytest.raises(SequenceError, match=r"rgb\.txt:7: expected a timestamp"):
        open_sequence(root)


# --- KITTI -------------------------------------------------------------------------------
def write_kitti_calib(path: Path, fx: float = 40.0) -> None:
    P = [fx, 0, 23.5, 0, 0, fx, 15.5, 0, 0, 0, 1, 0]
    line = " ".join(f"{v:.12e}" for v in P)
    path.write_text(f"P0: {line}\nP1: {line}\n")


def test_kitti_layout(tmp_path):
    root = tmp_path / "07"
    write_images(root / "image_0", [f"{i:06d}.png" for i in range(5)])
    write_kitti_calib(root / "calib.txt")
    (root / "times.txt").write_text("\n".join(f"{0.1 * i:.6e}" for i in range(5)))
    write_kitti(root / "poses.txt", Trajectory(np.arange(5.0), poses(5)))
    seq = open_sequence(root)
    assert seq.layout == "kitti" and seq.name == "07"
    assert seq.camera == PinholeCamera(W, H, 40.0, 40.0, 23.5, 15.5)
    np.testing.assert_allclose(seq.timestamps, 0.1 * np.arange(5))
    np.testing.assert_allclose(seq.ground_truth.poses, poses(5), atol=1e-8)
    np.testing.assert_allclose(seq.ground_truth.timestamps, seq.timestamps)


def test_kitti_official_tree_and_no_times(tmp_path):
    root = tmp_path / "dataset" / "sequences" / "05"
    write_images(root / "image_0", [f"{i:06d}.png" for i in range(3)])
    write_kitti_calib(root / "calib.txt")
    (tmp_path / "dataset" / "poses").mkdir(parents=True)
    write_kitti(tmp_path / "dataset" / "poses" / "05.txt", Trajectory(np.arange(3.0), poses(3)))
    seq = open_sequence(root)
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.1, 0.2])
    assert len(seq.ground_truth) == 3


def test_kitti_errors(tmp_path):
    root = tmp_path / "00"
    write_images(root / "image_0", [f"{i:06d}.png" for i in range(3)])
    with pytest.raises(CalibrationError, match=r"calib\.txt does not exist"):
        open_sequence(root)
    (root / "calib.txt").write_text("P1: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(CalibrationError, match=r"no 'P0:' line"):
        open_sequence(root)
    (root / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(CalibrationError, match=r"calib\.txt:1: P0 must be 12 numbers"):
        open_sequence(root)
    write_kitti_calib(root / "calib.txt", fx=-5.0)
    with pytest.raises(CalibrationError, match="non-positive"):
        open_sequence(root)
    write_kitti_calib(root / "calib.txt")
    (root / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(SequenceError, match=r"times\.txt has 2 timestamps but .* 3 images"):
        open_sequence(root)
    (root / "times.txt").write_text("0.0\n0.1\n0.2\n")
    write_kitti(root / "poses.txt", Trajectory(np.arange(4.0), poses(4)))
    with pytest.raises(GroundTruthError, match=r"holds 4 poses but the sequence has 3 images"):
        open_sequence(root)
    write_kitti(root / "poses.txt", Trajectory(np.arange(2.0), poses(2)))
    with pytest.raises(GroundTruthError, match=r"holds 2 poses .* --gt-mode trim"):
        open_sequence(root)
    trimmed = open_sequence(root, gt_mode="trim")  # the poses cover the first two images
    assert len(trimmed) == 2 and np.allclose(trimmed[1].gt_pose, poses(2)[1])
    assert len(open_sequence(root, gt_mode="ignore")) == 3
    (root / "poses.txt").write_text("1 0 0\n")
    with pytest.raises(GroundTruthError, match=r"poses\.txt:1: expected 12 numbers"):
        open_sequence(root)


# --- EuRoC -------------------------------------------------------------------------------
T_BS = make_pose(exp_so3(np.array([0.0, 0.0, np.pi / 2])), np.array([-0.02, -0.06, 0.01]))

SENSOR_YAML = """%YAML:1.0
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)
T_BS:
  cols: 4
  rows: 4
  data: [{tbs}]
rate_hz: 20
resolution: [{w}, {h}]
camera_model: pinhole
intrinsics: [40.0, 41.0, 23.5, 15.5] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def make_euroc(root: Path, n: int = 4, with_csv: bool = True) -> np.ndarray:
    cam0 = root / "mav0" / "cam0"
    ns = 1403636579763555584 + 50_000_000 * np.arange(n, dtype=np.int64)
    write_images(cam0 / "data", [f"{t}.png" for t in ns])
    if with_csv:
        rows = ["#timestamp [ns],filename", *(f"{t},{t}.png" for t in ns)]
        (cam0 / "data.csv").write_text("\n".join(rows) + "\n")
    tbs = ", ".join(repr(float(v)) for v in T_BS.ravel())
    (cam0 / "sensor.yaml").write_text(SENSOR_YAML.format(tbs=tbs, w=W, h=H))
    gt_dir = root / "mav0" / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True)
    gt_ns = ns[0] - 20_000_000 + 5_000_000 * np.arange(12 * n, dtype=np.int64)
    body = poses(len(gt_ns))
    q = matrix_to_quat(body[:, :3, :3])
    lines = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], ..."]
    for t, T, (x, y, z, w) in zip(gt_ns, body, q, strict=True):
        vals = ",".join(repr(float(v)) for v in (*T[:3, 3], w, x, y, z))
        lines.append(f"{t},{vals},0,0,0,0,0,0,0,0,0")
    (gt_dir / "data.csv").write_text("\n".join(lines) + "\n")
    return ns


def test_euroc_layout_camera_pose_is_body_times_tbs(tmp_path):
    root = tmp_path / "MH_01_easy"
    ns = make_euroc(root)
    seq = open_sequence(root)
    assert seq.layout == "euroc" and seq.name == "MH_01_easy" and len(seq) == 4
    assert isinstance(seq.camera, RadTanCamera)
    np.testing.assert_allclose(
        seq.camera.distortion[:4], [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    )
    np.testing.assert_allclose(seq.timestamps, ns / 1e9)
    # Frame k is at gt sample 4 + 10 k (gt every 5 ms from 20 ms before the first frame).
    body = poses(48)
    np.testing.assert_allclose(
        seq.ground_truth.poses, body[4 + 10 * np.arange(4)] @ T_BS, atol=1e-9
    )
    # Opening mav0 itself works too, and so does a cam0 without data.csv.
    assert len(open_sequence(root / "mav0")) == 4
    root2 = tmp_path / "V1_01"
    make_euroc(root2, with_csv=False)
    np.testing.assert_allclose(open_sequence(root2).timestamps, ns / 1e9)


def test_euroc_errors(tmp_path):
    root = tmp_path / "MH_02"
    make_euroc(root)
    sensor = root / "mav0" / "cam0" / "sensor.yaml"
    text = sensor.read_text()
    sensor.write_text(text.replace("intrinsics: [40.0, 41.0, 23.5, 15.5]", "intrinsics: [40.0]"))
    with pytest.raises(CalibrationError, match=r"sensor\.yaml: 'intrinsics' must be 4 numbers"):
        open_sequence(root)
    sensor.write_text(text.replace(f"resolution: [{W}, {H}]", "resolution: [64, 32]"))
    with pytest.raises(CalibrationError, match=r"says 64x32 but image .* is 48x32"):
        open_sequence(root)
    sensor.write_text(text.replace("  data: [", "  dat: ["))
    with pytest.raises(CalibrationError, match="T_BS must be a 4x4"):
        open_sequence(root)
    sensor.unlink()
    with pytest.raises(CalibrationError, match=r"sensor\.yaml does not exist"):
        open_sequence(root)
    sensor.write_text(text)
    gt = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    gt.write_text(gt.read_text().replace(",0,0,0,0,0,0,0,0,0\n", ",x,0,0,0,0,0,0,0,0\n", 1))
    assert open_sequence(root).ground_truth is not None  # extra columns are not read
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join(lines[:3]))
    with pytest.raises(GroundTruthError, match="does not cover"):
        open_sequence(root)


# --- video -------------------------------------------------------------------------------
def make_video(path: Path, n: int = 6, fps: float = 15.0) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert vw.isOpened()
    for i in range(n):
        vw.write(np.full((H, W, 3), 30 * i + 10, np.uint8))
    vw.release()


def test_video_layout(tmp_path):
    video = tmp_path / "clip.avi"
    make_video(video)
    write_camera_yaml(tmp_path / "camera.yaml", CAM)
    seq = open_sequence(video)
    assert seq.layout == "video" and seq.name == "clip" and len(seq) == 6
    np.testing.assert_allclose(seq.timestamps, np.arange(6) / 15.0)
    means = [f.image.mean() for f in seq]
    np.testing.assert_allclose(means, 30 * np.arange(6) + 10, atol=3)
    # Random access, backwards, and colour.
    assert abs(seq.read(4).image.mean() - 130) < 3 and abs(seq.read(1).image.mean() - 40) < 3
    f = seq.read(2, color=True)
    assert f.image.shape == (H, W, 3) and f.path == video and f.gt_pose is None
    seq.close()
    assert abs(seq.read(5).image.mean() - 160) < 3  # reopens after close
    # <stem>.yaml beats camera.yaml; a folder holding one video opens it.
    other = PinholeCamera(W, H, 99.0, 99.0, 23.5, 15.5)
    write_camera_yaml(tmp_path / "clip.yaml", other)
    assert open_sequence(video).camera == other
    assert open_sequence(tmp_path).camera == other


def test_video_errors(tmp_path):
    video = tmp_path / "clip.avi"
    make_video(video)
    with pytest.raises(CalibrationError, match=r"clip\.yaml or .*camera\.yaml"):
        open_sequence(video)
    write_camera_yaml(tmp_path / "camera.yaml", PinholeCamera(64, 48, 40, 40, 32, 24))
    with pytest.raises(CalibrationError, match="says 64x48 but the video is 48x32"):
        open_sequence(video)
    # A truncated file still claims all its frames; the missing ones fail when read.
    write_camera_yaml(tmp_path / "camera.yaml", CAM)
    cut = tmp_path / "cut.avi"
    vw = cv2.VideoWriter(str(cut), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    for i in range(10):
        vw.write(texture(i))
    vw.release()
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    seq = open_sequence(cut)
    seq.read(0)
    with pytest.raises(SequenceError, match=r"cut\.avi: frame 9 of 10 could not be decoded"):
        seq.read(9)
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"definitely not a video")
    write_camera_yaml(tmp_path / "broken.yaml", CAM)
    with pytest.raises(SequenceError, match=r"broken\.mp4"):
        open_sequence(bad)


# --- bad input, common to all layouts --------------------------------------------------
def test_missing_path_and_non_sequences(tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        open_sequence(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("hi")
    with pytest.raises(SequenceError, match="holds no images"):
        open_sequence(tmp_path / "empty")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(SequenceError, match="not a video"):
        open_sequence(tmp_path / "x.txt")
    with pytest.raises(ValueError, match="gt_mode"):
        open_sequence(tmp_path, gt_mode="maybe")  # type: ignore[arg-type]


def test_missing_camera_yaml(tmp_path):
    write_images(tmp_path, ["a.png"])
    with pytest.raises(CalibrationError, match="no camera.yaml"):
        open_sequence(tmp_path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("model: pinhole\nwidth: 48\nheight: 32\nfx: 40\nfy: 40\ncx: 23\n", r"missing key.*cy"),
        ("width: 48\nheight: 32\nfx: -40\nfy: 40\ncx: 23\ncy: 15\n", "positive"),
        ("width: '48'\nheight: 32\nfx: 40\nfy: 40\ncx: 23\ncy: 15\n", "width"),
        ("width: 48\nheight: 32\nfx: [40]\nfy: 40\ncx: 23\ncy: 15\n", "fx"),
        (
            "width: 48\nheight: 32\nfx: 40\nfy: 40\ncx: 23\ncy: 15\ndistortion: [1, 2]\n",
            "k1, k2, p1, p2",
        ),
        ("width: 48\n  height: : 32\n", "not valid YAML at line"),
        ("- 1\n- 2\n", "must hold a mapping"),
        ("", "must hold a mapping"),
    ],
)
def test_malformed_camera_yaml(tmp_path, text, message):
    write_images(tmp_path, ["a.png"])
    (tmp_path / "camera.yaml").write_text(text)
    with pytest.raises(CalibrationError, match=message) as info:
        open_sequence(tmp_path)
    assert "camera.yaml" in str(info.value)
    with pytest.raises(CalibrationError):
        load_camera_yaml(tmp_path / "camera.yaml")


def test_camera_yaml_roundtrip_and_comments(tmp_path):
    p = tmp_path / "camera.yaml"
    p.write_text(
        "# fr2\nmodel: pinhole\nwidth: 640\nheight: 480\nfx: 520.908620\nfy: 521.007327\n"
        "cx: 325.141442\ncy: 249.701764\n"
        "distortion: [0.231222, -0.784899, -0.003257, -0.000105, 0.917205]  # k1 k2 p1 p2 k3\n"
    )
    cam = load_camera_yaml(p)
    assert cam == TUM_CAMERAS[2]
    write_camera_yaml(tmp_path / "again.yaml", cam)
    assert load_camera_yaml(tmp_path / "again.yaml") == cam
    with pytest.raises(CalibrationError, match="does not exist"):
        load_camera_yaml(tmp_path / "none.yaml")


def test_camera_size_differs_from_images(tmp_path):
    make_folder(tmp_path, 2, camera=PinholeCamera(64, 48, 40, 40, 32, 24))
    with pytest.raises(
        CalibrationError, match=r"camera\.yaml says 64x48 but image .*frame0\.png is 48x32"
    ):
        open_sequence(tmp_path)


def test_bad_image_files_raise_when_read(tmp_path):
    make_folder(tmp_path, 2)
    cv2.imwrite(str(tmp_path / "frame2.png"), texture(9, W + 1, H))
    (tmp_path / "frame3.png").write_bytes(b"")
    full = (tmp_path / "frame0.png").read_bytes()
    (tmp_path / "frame4.png").write_bytes(full[: len(full) // 2])
    (tmp_path / "frame5.png").write_bytes(b"\x89PNG garbage garbage garbage IEND\xaeB`\x82")
    jpg = cv2.imencode(".jpg", texture(1))[1].tobytes()
    (tmp_path / "frame6.jpg").write_bytes(jpg[: len(jpg) - 40])
    seq = open_sequence(tmp_path)  # opening reads only the first image
    assert len(seq) == 7
    seq.read(1)
    cases = [
        (2, r"frame2\.png is 49x32 but the sequence's camera .* is 48x32"),
        (3, r"frame3\.png is an empty \(zero-byte\) file"),
        (4, r"frame4\.png is truncated"),
        (5, r"frame5\.png could not be decoded"),
        (6, r"frame6\.jpg is truncated"),
    ]
    for i, message in cases:
        with pytest.raises(SequenceError, match=message):
            seq.read(i)
    with pytest.raises(SequenceError, match=r"frame2\.png"):
        list(seq)


def test_times_txt_errors(tmp_path):
    make_folder(tmp_path, 3)
    times = tmp_path / "times.txt"
    times.write_text("0.0\n0.2\n0.1\n")
    with pytest.raises(SequenceError, match=r"times\.txt: line 3: .* is before"):
        open_sequence(tmp_path)
    times.write_text("0.0\n0.1\n0.1\n")
    with pytest.raises(SequenceError, match=r"times\.txt: line 3: .* duplicates"):
        open_sequence(tmp_path)
    times.write_text("0.0\n0.1\n")
    with pytest.raises(SequenceError, match="2 timestamps but the sequence has 3 images"):
        open_sequence(tmp_path)
    times.write_text("0.0\nzero\n0.2\n")
    with pytest.raises(SequenceError, match=r"times\.txt:2: expected a timestamp"):
        open_sequence(tmp_path)


def test_ground_truth_errors(tmp_path):
    make_folder(tmp_path, 3)
    (tmp_path / "times.txt").write_text("1.0\n2.0\n3.0\n")
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n")
    with pytest.raises(GroundTruthError, match=r"1 of 3 frames .* frame 2, t=3\.000000"):
        open_sequence(tmp_path)
    gt.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 1\n")
    with pytest.raises(GroundTruthError, match=r"groundtruth\.txt:2: expected 8 numbers"):
        open_sequence(tmp_path)
    gt.write_text("1.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 1\n")
    with pytest.raises(GroundTruthError, match=r"groundtruth\.txt:2: timestamp"):
        open_sequence(tmp_path)
    (tmp_path / "times.txt").unlink()
    gt.write_text("1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(GroundTruthError, match="no times.txt"):
        open_sequence(tmp_path)


def test_errors_are_project_types(tmp_path):
    for exc in (SequenceError, CalibrationError, GroundTruthError):
        assert issubclass(exc, VoFrontError) and issubclass(exc, ValueError)


# --- real data ---------------------------------------------------------------------------
def test_real_tum_fr2_desk(shared_sequences):
    seq = open_sequence(shared_sequences / "tum_fr2_desk_20")
    assert seq.layout == "tum" and len(seq) == 20
    assert seq.camera == TUM_CAMERAS[2]
    assert seq.camera.size == (640, 480)
    assert seq.ground_truth is not None and len(seq.ground_truth) == 20
    first = seq.read(0)
    assert first.image.shape == (480, 640) and first.image.dtype == np.uint8
    assert first.gt_pose is not None and first.gt_pose.shape == (4, 4)
    assert abs(first.timestamp - 1311868169.163498) < 1e-6
    # Associated poses lie within 20 ms of the frames; the camera moves ~0.44 m.
    steps = np.linalg.norm(np.diff(seq.ground_truth.positions, axis=0), axis=1)
    assert 0.2 < steps.sum() < 1.0 and steps.max() < 0.1
    assert all(f.gt_pose is not None for f in seq)


def test_real_kitti00(shared_sequences):
    seq = open_sequence(shared_sequences / "kitti00_0100_0119")
    assert seq.layout == "kitti" and len(seq) == 20
    cam = seq.camera
    assert isinstance(cam, PinholeCamera) and cam.size == (1241, 376)
    np.testing.assert_allclose(
        [cam.fx, cam.fy, cam.cx, cam.cy], [718.856, 718.856, 607.1928, 185.2157]
    )
    assert len(seq.ground_truth) == 20
    np.testing.assert_allclose(seq.read(0).gt_pose[:3, 3], [-4.934649, -2.926167, 84.31338])
    assert abs(seq.timestamps[0] - 10.36867) < 1e-9
    steps = np.linalg.norm(np.diff(seq.ground_truth.positions, axis=0), axis=1)
    assert 5.0 < steps.sum() < 10.0  # about 7.4 m
    assert seq.read(19).image.shape == (376, 1241)
