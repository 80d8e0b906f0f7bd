"""EuRoC MAV (ASL format): mav0/cam0/{data/, data.csv, sensor.yaml}, ground-truth csv.

EuRoC ground truth is the body (IMU) pose ``world_T_body``; the camera pose is
``world_T_body @ T_BS`` with ``T_BS`` (body_T_sensor) from cam0/sensor.yaml.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from geometry.camera import Camera, EquidistantCamera, PinholeCamera, RadTanCamera
from geometry.so3 import make_pose, quat_to_matrix
from geometry.trajectory import Trajectory
from vo_front.errors import CalibrationError, GroundTruthError, SequenceError
from vo_front.sequences.base import ImageSequence
from vo_front.sequences.calibration import load_camera_yaml
from vo_front.sequences.common import (
    GtMode,
    attach_ground_truth,
    check_first_image,
    check_increasing,
    list_images,
    listed_file_exists,
    read_columns,
)

_GT_COLS = "timestamp[ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, ..."


def _mav_dir(root: Path) -> Path:
    return root / "mav0" if (root / "mav0").is_dir() else root


def _int_ns(path: Path, lineno: int | None, s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        v = -1
    if not 0 <= v < 2**63:  # an int64 of nanoseconds
        where = f"{path}:{lineno}" if lineno else f"{path}"
        raise SequenceError(f"{where}: expected an integer timestamp in ns, got {s!r}")
    return v


def read_sensor_yaml(path: Path) -> tuple[dict, np.ndarray]:
    """Parse an EuRoC sensor.yaml: (raw mapping, T_BS 4x4)."""
    if not path.is_file():
        raise CalibrationError(
            f"EuRoC camera calibration {path} does not exist; restore sensor.yaml or write "
            "camera.yaml in the sequence folder (see docs/data_formats.md)"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"cannot read EuRoC calibration {path}: {e}") from None
    text = re.sub(r"^%YAML:?\s*1\.\d+\s*$", "", text, count=1, flags=re.MULTILINE)
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, ValueError, OverflowError, RecursionError):
        raise CalibrationError(f"EuRoC calibration {path} is not valid YAML") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"EuRoC calibration {path} must be a YAML mapping")
    try:
        tbs = data["T_BS"]
        T = np.asarray(tbs["data"] if isinstance(tbs, dict) else tbs, dtype=np.float64)
        T = T.reshape(4, 4)
    except (KeyError, TypeError, ValueError):
        raise CalibrationError(
            f"{path}: T_BS must be a 4x4 matrix given as {{rows: 4, cols: 4, data: [16 numbers]}}"
        ) from None
    if not np.all(np.isfinite(T)) or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise CalibrationError(f"{path}: T_BS is not a rigid transform (bottom row 0 0 0 1)")
    return data, T


def camera_from_sensor_yaml(path: Path, data: dict) -> Camera:
    """Camera from EuRoC's resolution / intrinsics / distortion_model / coefficients."""

    def get(key: str, n: int | None) -> list:
        v = data.get(key)
        ok = isinstance(v, list) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v
        )
        if not ok or (n is not None and len(v) != n):
            size = f"{n} numbers" if n else "a list of numbers"
            raise CalibrationError(f"{path}: '{key}' must be {size}, got {v!r}")
        return v

    if data.get("camera_model", "pinhole") != "pinhole":
        raise CalibrationError(
            f"{path}: camera_model {data.get('camera_model')!r} is not supported (pinhole only)"
        )
    w, h = get("resolution", 2)
    if not (float(w).is_integer() and float(h).is_integer()):
        raise CalibrationError(f"{path}: 'resolution' must be two integers, got {[w, h]!r}")
    fx, fy, cx, cy = get("intrinsics", 4)
    model = str(data.get("distortion_model", "radial-tangential")).lower()
    dist = get("distortion_coefficients", None) if "distortion_coefficients" in data else []
    try:
        if model in ("radial-tangential", "radtan", "plumb_bob"):
            if not any(dist):
                return PinholeCamera(int(w), int(h), fx, fy, cx, cy)
            return RadTanCamera(int(w), int(h), fx, fy, cx, cy, dist)
        if model in ("equidistant", "fisheye"):
            return EquidistantCamera(int(w), int(h), fx, fy, cx, cy, dist)
    except ValueError as e:
        raise CalibrationError(f"{path}: {e}") from None
    raise CalibrationError(
        f"{path}: distortion_model {model!r} is not supported; use radial-tangential or equidistant"
    )


def read_euroc_groundtruth(path: Path, T_BS: np.ndarray) -> Trajectory:
    """state_groundtruth_estimate0/data.csv -> world_T_camera (seconds)."""
    try:
        rows = read_columns(path, 8, _GT_COLS)
    except SequenceError as e:
        raise GroundTruthError(str(e)) from None
    if not rows:
        raise GroundTruthError(f"ground truth {path} holds no poses")
    ns = np.empty(len(rows), dtype=np.int64)
    vals = np.empty((len(rows), 7))
    for k, (n, f) in enumerate(rows):
        try:
            ns[k] = int(f[0])
            vals[k] = [float(x) for x in f[1:8]]
        except ValueError:
            raise GroundTruthError(f"{path}:{n}: expected numbers ({_GT_COLS})") from None
        if not np.all(np.isfinite(vals[k])) or np.linalg.norm(vals[k, 3:7]) < 1e-6:
            raise GroundTruthError(f"{path}:{n}: NaN/inf value or zero quaternion")
    ts = ns / 1e9
    try:
        check_increasing(ts, path, [n for n, _ in rows])
    except SequenceError as e:
        raise GroundTruthError(str(e)) from None
    q_xyzw = vals[:, [4, 5, 6, 3]]  # EuRoC stores w first
    world_T_body = make_pose(quat_to_matrix(q_xyzw), vals[:, :3])
    return Trajectory(ts, world_T_body @ T_BS)


def open_euroc(root: Path, gt_max_dt: float = 0.02, gt_mode: GtMode = "require") -> ImageSequence:
    """Read a EuRoC MAV sequence (left camera cam0)."""
    mav = _mav_dir(root)
    cam_dir = mav / "cam0"
    data_dir = cam_dir / "data"
    if not data_dir.is_dir():
        raise SequenceError(f"EuRoC sequence {root} has no {data_dir}; expected mav0/cam0/data/")
    index = cam_dir / "data.csv"
    if index.is_file():
        rows = read_columns(index, 2, "'timestamp [ns], filename'")
        ns = np.array([_int_ns(index, n, f[0]) for n, f in rows], dtype=np.int64)
        paths = []
        for n, f in rows:
            p = data_dir / f[1]
            if not listed_file_exists(p):
                raise SequenceError(f"{index}:{n}: image {p} does not exist; restore it")
            paths.append(p)
        lines = [n for n, _ in rows]
    else:
        paths = list_images(data_dir)
        ns = np.array([_int_ns(p, None, p.stem) for p in paths], dtype=np.int64)
        index, lines = data_dir, None
    if not paths:
        raise SequenceError(f"EuRoC folder {data_dir} holds no images")
    ts = ns / 1e9
    check_increasing(ts, index, lines)

    sensor = cam_dir / "sensor.yaml"
    cam_yaml = root / "camera.yaml"
    T_BS = None
    if cam_yaml.is_file():
        camera, calib = load_camera_yaml(cam_yaml), cam_yaml
        if sensor.is_file():
            T_BS = read_sensor_yaml(sensor)[1]
    else:
        data, T_BS = read_sensor_yaml(sensor)
        camera, calib = camera_from_sensor_yaml(sensor, data), sensor
    check_first_image(camera, paths[0], calib)

    gt = None
    keep = np.ones(len(paths), dtype=bool)
    gt_path = mav / "state_groundtruth_estimate0" / "data.csv"
    if gt_mode != "ignore" and gt_path.is_file():
        if T_BS is None:
            raise CalibrationError(
                f"{gt_path} gives body poses but there is no {sensor} with T_BS to turn them "
                "into camera poses; restore sensor.yaml or pass gt_mode='ignore'"
            )
        full = read_euroc_groundtruth(gt_path, T_BS)
        gt, keep = attach_ground_truth(full, ts, gt_path, gt_max_dt, gt_mode)
    paths = [p for p, k in zip(paths, keep, strict=True) if k]
    name = root.name if root.name != "mav0" else root.parent.name
    return ImageSequence(name, root, camera, paths, ts[keep], gt, layout="euroc")
