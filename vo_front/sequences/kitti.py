"""KITTI odometry: image_0/ (or image_2/), calib.txt (P0 / P2), times.txt, poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from geometry.camera import Camera, PinholeCamera
from vo_front.errors import CalibrationError, SequenceError
from vo_front.sequences.base import ImageSequence, decode_image
from vo_front.sequences.calibration import load_camera_yaml
from vo_front.sequences.common import (
    GtMode,
    check_first_image,
    list_images,
    load_gt_file,
    read_times,
)

KITTI_RATE_HZ = 10.0


def read_kitti_calib(path: Path, key: str, width: int, height: int) -> PinholeCamera:
    """Pinhole camera from the ``key`` (e.g. ``P0``) 3x4 projection matrix in calib.txt."""
    if not path.is_file():
        raise CalibrationError(
            f"KITTI calibration {path} does not exist; restore calib.txt or write camera.yaml "
            "(see docs/data_formats.md)"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"cannot read {path}: {e}") from None
    for n, line in enumerate(text.splitlines(), start=1):
        name, _, rest = line.partition(":")
        if name.strip() != key:
            continue
        try:
            P = np.array([float(v) for v in rest.split()]).reshape(3, 4)
        except ValueError:
            raise CalibrationError(
                f"{path}:{n}: {key} must be 12 numbers (3x4 projection matrix, row-major)"
            ) from None
        fx, fy, cx, cy = P[0, 0], P[1, 1], P[0, 2], P[1, 2]
        if not (np.all(np.isfinite(P)) and fx > 0 and fy > 0):
            raise CalibrationError(f"{path}:{n}: {key} has non-positive or non-finite focal length")
        return PinholeCamera(width, height, float(fx), float(fy), float(cx), float(cy))
    raise CalibrationError(f"{path} has no '{key}:' line (the 3x4 projection of this camera)")


def _find_poses(root: Path) -> Path | None:
    for p in (root / "poses.txt", root / "poses" / f"{root.name}.txt"):
        if p.is_file():
            return p
    # Official layout: dataset/sequences/00/... and dataset/poses/00.txt
    p = root.parent.parent / "poses" / f"{root.name}.txt"
    return p if root.parent.name == "sequences" and p.is_file() else None


def open_kitti(root: Path, gt_max_dt: float = 0.02, gt_mode: GtMode = "require") -> ImageSequence:
    """Read a KITTI odometry sequence folder (left grey camera, else left colour)."""
    del gt_max_dt  # KITTI poses are one per image, no time association
    img_dir, key = (
        (root / "image_0", "P0")
        if (root / "image_0").is_dir()
        else (
            root / "image_2",
            "P2",
        )
    )
    images = list_images(img_dir)
    if not images:
        raise SequenceError(f"KITTI folder {img_dir} holds no images; expected 000000.png, ...")
    cam_path = root / "camera.yaml"
    camera: Camera
    if cam_path.is_file():
        camera = load_camera_yaml(cam_path)
        check_first_image(camera, images[0], cam_path)
    else:
        h, w = decode_image(images[0]).shape[:2]
        camera = read_kitti_calib(root / "calib.txt", key, w, h)
    times = root / "times.txt"
    if times.is_file():
        ts = read_times(times, len(images))
    else:
        ts = np.arange(len(images), dtype=np.float64) / KITTI_RATE_HZ
    gt = None
    poses = _find_poses(root)
    if gt_mode != "ignore" and poses is not None:
        gt = load_gt_file(poses, len(images), ts, trim=gt_mode == "trim")
        images, ts = images[: len(gt)], ts[: len(gt)]
    return ImageSequence(root.name, root, camera, images, ts, gt, layout="kitti")
