"""Camera models, epipolar geometry, trajectories, metrics and the gtsam smoother."""

from geometry.camera import (
    Camera,
    EquidistantCamera,
    PinholeCamera,
    RadTanCamera,
    camera_from_dict,
)
from geometry.metrics import (
    ATE,
    RPE,
    align_trajectory,
    ate_rmse,
    path_length,
    relative_pose_error,
    umeyama_alignment,
)
from geometry.trajectory import Trajectory, read_kitti, read_tum, write_kitti, write_tum

__all__ = [
    "ATE",
    "RPE",
    "align_trajectory",
    "ate_rmse",
    "path_length",
    "relative_pose_error",
    "umeyama_alignment",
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
