"""Photo-textured synthetic sequences with exact ground truth.

A room of textured planes (walls, floor, ceiling, boxes) rendered with a
per-pixel z-buffer along smooth camera paths; TUM-layout output with poses,
depth maps and ground-truth point tracks. See docs/synthetic.md.

    from synthetic import SyntheticConfig, render_sequence
    path = render_sequence("out/", SyntheticConfig(frames=100, profile="fast"))
"""

from synthetic.config import PROFILES, SyntheticConfig
from synthetic.errors import SyntheticConfigError, SyntheticError, SyntheticFileError
from synthetic.pairs import PAIR_PROFILES, RenderedPair, render_pair
from synthetic.scene import SyntheticScene, make_camera
from synthetic.sequence import render_sequence, render_sequence_stats
from synthetic.tracks import (
    DEPTH_SCALE,
    SequenceGroundTruth,
    gt_tracks,
    load_depth,
    sample_depth,
)
from synthetic.trajectory_profiles import CameraPath, camera_path, path_stats

__all__ = [
    "DEPTH_SCALE",
    "PAIR_PROFILES",
    "PROFILES",
    "CameraPath",
    "RenderedPair",
    "SequenceGroundTruth",
    "SyntheticConfig",
    "SyntheticConfigError",
    "SyntheticError",
    "SyntheticFileError",
    "SyntheticScene",
    "camera_path",
    "gt_tracks",
    "load_depth",
    "make_camera",
    "path_stats",
    "render_pair",
    "render_sequence",
    "render_sequence_stats",
    "sample_depth",
]
