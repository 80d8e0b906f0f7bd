"""camera.yaml reading / writing and the published TUM RGB-D calibrations."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from geometry.camera import Camera, PinholeCamera, RadTanCamera, camera_from_dict
from vo_front.errors import CalibrationError

__all__ = ["TUM_CAMERAS", "load_camera_yaml", "tum_camera_for", "write_camera_yaml"]

_DOC = "see docs/data_formats.md for the camera.yaml format"


def load_camera_yaml(path: str | Path) -> Camera:
    """Read a camera.yaml (model, width, height, fx, fy, cx, cy, distortion) into a Camera.

    Raises CalibrationError naming the file for a missing file, bad YAML, missing
    keys, wrong types or impossible values.
    """
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"camera file {p} does not exist; write one ({_DOC})")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"cannot read camera file {p}: {e}") from None
    # OpenCV-style files start with "%YAML:1.0", which PyYAML rejects.
    text = re.sub(r"^%YAML:?\s*1\.\d+\s*$", "", text, count=1, flags=re.MULTILINE)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise CalibrationError(f"camera file {p} is not valid YAML{where}; {_DOC}") from None
    except (ValueError, OverflowError, RecursionError) as e:  # e.g. 2001-13-45 read as a date
        raise CalibrationError(f"camera file {p} is not valid YAML ({e}); {_DOC}") from None
    if not isinstance(data, dict):
        raise CalibrationError(
            f"camera file {p} must hold a mapping of keys (model, width, height, fx, fy, cx, "
            f"cy, distortion), got {type(data).__name__}; {_DOC}"
        )
    try:
        return camera_from_dict(data)
    except ValueError as e:
        raise CalibrationError(f"camera file {p}: {e}; {_DOC}") from None


def write_camera_yaml(path: str | Path, camera: Camera) -> None:
    """Write ``camera`` as camera.yaml (readable by ``load_camera_yaml``)."""
    d = camera.to_dict()
    lines = [f"model: {d['model']}", f"width: {d['width']}", f"height: {d['height']}"]
    lines += [f"{k}: {d[k]!r}" for k in ("fx", "fy", "cx", "cy")]
    lines.append("distortion: [" + ", ".join(repr(v) for v in d["distortion"]) + "]")
    Path(path).write_text("\n".join(lines) + "\n")


# Published calibration of the TUM RGB-D colour cameras (640x480, OpenCV radtan).
# https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats#intrinsic_camera_calibration_of_the_kinect
TUM_CAMERAS: dict[int, Camera] = {
    1: RadTanCamera(
        640,
        480,
        517.306408,
        516.469215,
        318.643040,
        255.313989,
        [0.262383, -0.953104, -0.005358, 0.002628, 1.163314],
    ),
    2: RadTanCamera(
        640,
        480,
        520.908620,
        521.007327,
        325.141442,
        249.701764,
        [0.231222, -0.784899, -0.003257, -0.000105, 0.917205],
    ),
    # freiburg3 images are published already undistorted.
    3: PinholeCamera(640, 480, 535.4, 539.2, 320.1, 247.6),
}

_TUM_NAME = re.compile(r"(?:^|[^a-z0-9])(?:freiburg|fr)_?([123])(?![0-9])")


def tum_camera_for(folder: Path) -> Camera | None:
    """The published TUM camera if the folder name says freiburg1/2/3 (or fr1/fr2/fr3)."""
    m = _TUM_NAME.search(Path(folder).name.lower())
    return TUM_CAMERAS[int(m.group(1))] if m else None
