"""Photo-textured synthetic sequences with exact ground truth.

A room of textured planes (walls, floor, ceiling, boxes) rendered with a
per-pixel z-buffer along smooth camera paths; TUM-layout output with poses,
depth maps and ground-truth point tracks. See docs/synthetic.md.

    from vo_front.synthetic import SyntheticConfig, render_sequence
    path = render_sequence("out/", SyntheticConfig(frames=100, profile="fast"))
"""

from vo_front.synthetic.config import PROFILES, SyntheticConfig, SyntheticConfigError
from vo_front.synthetic.pairs import PAIR_PROFILES, RenderedPair, render_pair
from vo_front.synthetic.scene import SyntheticScene, make_camera
from vo_front.synthetic.sequence import render_sequence, render_sequence_stats
from vo_front.synthetic.tracks import (
    DEPTH_SCALE,
    SequenceGroundTruth,
    gt_tracks,
    load_depth,
    sample_depth,
)
from vo_front.synthetic.trajectory_profiles import CameraPath, camera_path, path_stats

__all__ = [
    "DEPTH_SCALE",
    "PAIR_PROFILES",
    "PROFILES",
    "CameraPath",
    "RenderedPair",
    "SequenceGroundTruth",
    "SyntheticConfig",
    "SyntheticConfigError",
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
