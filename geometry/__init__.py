"""Camera models, epipolar geometry, trajectories, metrics and the gtsam smoother."""

from geometry.camera import (
    Camera,
    EquidistantCamera,
    PinholeCamera,
    RadTanCamera,
    camera_from_dict,
)
from geometry.trajectory import Trajectory, read_kitti, read_tum, write_kitti, write_tum

__all__ = [
    "Camera",
    "EquidistantCamera",
    "PinholeCamera",
    "RadTanCamera",
    "Trajectory",
    "camera_from_dict",
    "read_kitti",
    "read_tum",
    "write_kitti",
    "write_tum",
]
