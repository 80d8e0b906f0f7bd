"""Monocular sequence readers: ``open_sequence(path)`` detects the layout.

Layouts (docs/data_formats.md): plain image folder + camera.yaml, TUM RGB-D,
KITTI odometry, EuRoC MAV, and a video file with its camera yaml. Live input (a camera,
a stream, a file read as one) is `LiveSource` / `open_camera` (`vo_front.sequences.live`).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vo_front.errors import SequenceError
from vo_front.sequences.base import Frame, ImageSequence, Sequence, decode_image
from vo_front.sequences.calibration import (
    TUM_CAMERAS,
    load_camera_yaml,
    tum_camera_for,
    write_camera_yaml,
)
from vo_front.sequences.common import GT_MODES, IMAGE_SUFFIXES, VIDEO_SUFFIXES, GtMode
from vo_front.sequences.euroc import open_euroc
from vo_front.sequences.folder import open_folder
from vo_front.sequences.kitti import open_kitti
from vo_front.sequences.live import LiveFrameError, LiveSource, PacedCapture, open_camera
from vo_front.sequences.tum import open_tum
from vo_front.sequences.video import VideoSequence, open_video

__all__ = [
    "TUM_CAMERAS",
    "Frame",
    "ImageSequence",
    "LiveFrameError",
    "LiveSource",
    "PacedCapture",
    "Sequence",
    "VideoSequence",
    "decode_image",
    "detect_layout",
    "load_camera_yaml",
    "open_camera",
    "open_euroc",
    "open_folder",
    "open_kitti",
    "open_sequence",
    "open_tum",
    "open_video",
    "tum_camera_for",
    "write_camera_yaml",
]

LAYOUTS = ("folder", "tum", "kitti", "euroc", "video")


def detect_layout(path: str | PathLike[str]) -> str:
    """Which layout ``path`` holds: folder | tum | kitti | euroc | video (SequenceError if none)."""
    p = Path(path)
    if not p.exists():
        raise SequenceError(f"sequence path {p} does not exist; check the path")
    if p.is_file():
        if p.suffix.lower() in VIDEO_SUFFIXES:
            return "video"
        raise SequenceError(
            f"{p} is a file but not a video ({', '.join(VIDEO_SUFFIXES)}); pass a sequence "
            "folder or a video file"
        )
    if (p / "mav0" / "cam0").is_dir() or (p.name == "mav0" and (p / "cam0").is_dir()):
        return "euroc"
    if (p / "rgb.txt").is_file():
        return "tum"
    if (p / "image_0").is_dir() or (p / "image_2").is_dir():
        return "kitti"
    try:
        entries = [q for q in p.iterdir() if q.is_file() and not q.name.startswith(".")]
    except OSError as e:
        raise SequenceError(f"cannot list folder {p}: {e.strerror}") from None
    if any(q.suffix.lower() in IMAGE_SUFFIXES for q in entries):
        return "folder"
    videos = [q for q in entries if q.suffix.lower() in VIDEO_SUFFIXES]
    if len(videos) == 1:
        return "video"
    raise SequenceError(
        f"folder {p} holds no images and no single video; expected images + camera.yaml, a "
        "TUM (rgb.txt), KITTI (image_0/), EuRoC (mav0/) folder or a video file "
        "(see docs/data_formats.md)"
    )


def open_sequence(
    path: str | PathLike[str],
    *,
    gt_max_dt: float = 0.02,
    gt_mode: GtMode = "require",
) -> Sequence:
    """Open a sequence, detecting its layout; frames are read lazily.

    ``gt_max_dt``: tolerance (s) for matching timestamped ground truth to frames.
    ``gt_mode``: ``"require"`` (ground truth, where present, must cover every frame,
    else GroundTruthError), ``"trim"`` (drop leading / trailing frames outside the
    ground truth's time range) or ``"ignore"`` (do not load ground truth).
    """
    if gt_mode not in GT_MODES:
        raise ValueError(f"gt_mode must be one of {list(GT_MODES)}, got {gt_mode!r}")
    if not gt_max_dt >= 0:
        raise ValueError(f"gt_max_dt must be >= 0 seconds, got {gt_max_dt!r}")
    p = Path(path).expanduser()
    layout = detect_layout(p)
    if layout == "video":
        if p.is_dir():
            p = next(
                q for q in sorted(p.iterdir()) if q.is_file() and q.suffix.lower() in VIDEO_SUFFIXES
            )
        return open_video(p)
    reader = {"folder": open_folder, "tum": open_tum, "kitti": open_kitti, "euroc": open_euroc}
    return reader[layout](p, gt_max_dt=gt_max_dt, gt_mode=gt_mode)
