"""Plain folder: images (natural sort), camera.yaml, optional times.txt and ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vo_front.errors import CalibrationError, GroundTruthError, SequenceError
from vo_front.sequences.base import ImageSequence
from vo_front.sequences.calibration import load_camera_yaml
from vo_front.sequences.common import (
    GtMode,
    attach_ground_truth,
    check_first_image,
    list_images,
    load_gt_file,
    read_times,
)


def open_folder(root: Path, gt_max_dt: float = 0.02, gt_mode: GtMode = "require") -> ImageSequence:
    """Read a plain image folder (see docs/data_formats.md)."""
    images = list_images(root)
    if not images:
        raise SequenceError(f"folder {root} holds no images (.png, .jpg, ...); point at a sequence")
    cam_path = root / "camera.yaml"
    if not cam_path.is_file():
        raise CalibrationError(
            f"folder {root} has {len(images)} images but no camera.yaml; write one beside "
            "them (see docs/data_formats.md)"
        )
    camera = load_camera_yaml(cam_path)
    check_first_image(camera, images[0], cam_path)
    times_path = root / "times.txt"
    ts = read_times(times_path, len(images)) if times_path.is_file() else None
    gt = None
    keep = np.ones(len(images), dtype=bool)
    if gt_mode != "ignore":
        poses_path, tum_path = root / "poses.txt", root / "groundtruth.txt"
        if poses_path.is_file():
            base = ts if ts is not None else np.arange(len(images), dtype=np.float64)
            gt = load_gt_file(poses_path, len(images), base, trim=gt_mode == "trim")
            keep[len(gt) :] = False
        elif tum_path.is_file():
            full = load_gt_file(tum_path, len(images), np.zeros(0))
            if ts is None:
                if len(full) != len(images):
                    raise GroundTruthError(
                        f"{tum_path} has {len(full)} timestamped poses for {len(images)} images "
                        f"and there is no times.txt to match them; add {times_path} (one "
                        "timestamp per image) or give one pose per image"
                    )
                ts, gt = full.timestamps, full
            else:
                gt, keep = attach_ground_truth(full, ts, tum_path, gt_max_dt, gt_mode)
    if ts is None:
        ts = np.arange(len(images), dtype=np.float64)
    paths = [p for p, k in zip(images, keep, strict=True) if k]
    return ImageSequence(root.name, root, camera, paths, ts[keep], gt, layout="folder")
