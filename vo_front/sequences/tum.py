"""TUM RGB-D: rgb.txt (timestamp filename), rgb/, groundtruth.txt (TUM trajectory)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vo_front.errors import CalibrationError, SequenceError
from vo_front.sequences.base import ImageSequence
from vo_front.sequences.calibration import load_camera_yaml, tum_camera_for
from vo_front.sequences.common import (
    GtMode,
    attach_ground_truth,
    check_first_image,
    check_increasing,
    listed_file_exists,
    load_gt_file,
    parse_float,
    read_columns,
)


def open_tum(root: Path, gt_max_dt: float = 0.02, gt_mode: GtMode = "require") -> ImageSequence:
    """Read a TUM RGB-D sequence folder (colour stream only)."""
    index = root / "rgb.txt"
    rows = read_columns(index, 2, "'timestamp filename'")
    if not rows:
        raise SequenceError(f"{index} lists no images; expected lines 'timestamp rgb/<file>.png'")
    ts = np.array([parse_float(index, n, f[0]) for n, f in rows])
    check_increasing(ts, index, [n for n, _ in rows])
    paths = []
    for n, f in rows:
        p = root / f[1]
        if not listed_file_exists(p):
            raise SequenceError(f"{index}:{n}: image {p} does not exist; restore it or remove line")
        paths.append(p)

    cam_path = root / "camera.yaml"
    if cam_path.is_file():
        camera, calib = load_camera_yaml(cam_path), str(cam_path)
    else:
        camera = tum_camera_for(root)
        if camera is None:
            raise CalibrationError(
                f"TUM sequence {root} has no camera.yaml and its folder name does not say "
                "freiburg1/2/3 (or fr1/fr2/fr3); write camera.yaml (see docs/data_formats.md)"
            )
        calib = f"the published TUM calibration for {root.name}"
    check_first_image(camera, paths[0], calib)

    gt = None
    keep = np.ones(len(paths), dtype=bool)
    gt_path = root / "groundtruth.txt"
    if gt_mode != "ignore" and gt_path.is_file():
        full = load_gt_file(gt_path, len(paths), np.zeros(0))
        gt, keep = attach_ground_truth(full, ts, gt_path, gt_max_dt, gt_mode)
    paths = [p for p, k in zip(paths, keep, strict=True) if k]
    return ImageSequence(root.name, root, camera, paths, ts[keep], gt, layout="tum")
