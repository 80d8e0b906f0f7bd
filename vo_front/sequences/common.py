"""Helpers shared by the readers: listing images, timestamp files, ground-truth attachment."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

import numpy as np

from geometry.camera import Camera
from geometry.trajectory import Trajectory, read_kitti, read_tum
from vo_front.errors import CalibrationError, GroundTruthError, SequenceError
from vo_front.sequences.base import decode_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm")

GtMode = Literal["require", "trim", "ignore"]
GT_MODES = ("require", "trim", "ignore")


def natural_key(name: str) -> list[int | str]:
    """Sort key where 'img2' < 'img10'."""
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    """Image files directly inside ``folder``, natural-sorted (hidden files skipped)."""
    files = [
        p
        for p in folder.iterdir()
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
    ]
    return sorted(files, key=lambda p: natural_key(p.name))


def listed_file_exists(path: Path) -> bool:
    """``path.is_file()`` for a name read from an index file: False, not OSError, for a
    name the OS rejects (too long, ...)."""
    try:
        return path.is_file()
    except OSError:
        return False


def check_increasing(ts: np.ndarray, path: Path, lines: list[int] | None = None) -> None:
    """SequenceError naming the file (and line) if timestamps are not strictly increasing."""
    if not np.all(np.isfinite(ts)):
        k = int(np.flatnonzero(~np.isfinite(ts))[0])
        where = f"line {lines[k]}" if lines else f"entry {k + 1}"
        raise SequenceError(f"{path}: {where}: timestamp is NaN or inf")
    d = np.diff(ts)
    if np.any(d <= 0):
        k = int(np.flatnonzero(d <= 0)[0]) + 1
        where = f"line {lines[k]}" if lines else f"entry {k + 1}"
        what = "duplicates" if d[k - 1] == 0 else "is before"
        raise SequenceError(
            f"{path}: {where}: timestamp {float(ts[k])!r} {what} the previous one "
            f"({float(ts[k - 1])!r}); "
            "frame timestamps must be strictly increasing: fix or remove that entry"
        )


def read_columns(path: Path, min_cols: int, what: str) -> list[tuple[int, list[str]]]:
    """Non-comment rows of a text table as (line number, fields); commas or spaces."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise SequenceError(f"cannot read {path}: {e}") from None
    rows = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) < min_cols:
            raise SequenceError(f"{path}:{n}: expected {what}, got {line!r}")
        rows.append((n, fields))
    return rows


def parse_float(path: Path, lineno: int, s: str, what: str = "a timestamp") -> float:
    try:
        return float(s)
    except ValueError:
        raise SequenceError(f"{path}:{lineno}: expected {what}, got {s!r}") from None


def read_times(path: Path, count: int) -> np.ndarray:
    """times.txt: one timestamp (seconds) per line, one line per image, increasing."""
    rows = read_columns(path, 1, "one timestamp (seconds) per line")
    for n, fields in rows:
        if len(fields) != 1:
            raise SequenceError(f"{path}:{n}: expected one timestamp per line, got {fields}")
    ts = np.array([parse_float(path, n, f[0]) for n, f in rows], dtype=np.float64)
    if len(ts) != count:
        raise SequenceError(
            f"{path} has {len(ts)} timestamps but the sequence has {count} images; "
            "times.txt needs exactly one line per image"
        )
    check_increasing(ts, path, [n for n, _ in rows])
    return ts


def check_first_image(camera: Camera, first: Path, calib: Path | str) -> tuple[int, int]:
    """Read the first image; CalibrationError if its size differs from the camera's."""
    img = decode_image(first)
    h, w = img.shape[:2]
    if (w, h) != camera.size:
        raise CalibrationError(
            f"{calib} says {camera.width}x{camera.height} but image {first} is {w}x{h}; "
            "fix width/height (and scale fx, fy, cx, cy) in the calibration"
        )
    return w, h


def load_gt_file(
    path: Path, frame_count: int, frame_ts: np.ndarray, trim: bool = False
) -> Trajectory:
    """groundtruth.txt (TUM, timestamped) or poses.txt (KITTI, one per image) as read.
    ``trim``: a KITTI file with fewer poses than images covers the first images only."""
    try:
        if _is_kitti_name(path):
            traj = read_kitti(path)
            if len(traj) > frame_count or (len(traj) < frame_count and not trim):
                raise GroundTruthError(
                    f"{path} holds {len(traj)} poses but the sequence has {frame_count} "
                    "images; a KITTI poses file needs exactly one pose per image, in order "
                    "(with fewer poses, --gt-mode trim runs the images they cover)"
                )
            return Trajectory(frame_ts[: len(traj)], traj.poses)
        return read_tum(path)
    except GroundTruthError:
        raise
    except ValueError as e:
        raise GroundTruthError(f"ground truth {path} is malformed: {e}") from None


def _is_kitti_name(path: Path) -> bool:
    return path.name == "poses.txt" or path.parent.name == "poses"


def attach_ground_truth(
    gt: Trajectory,
    frame_ts: np.ndarray,
    source: Path,
    max_dt: float,
    mode: GtMode,
) -> tuple[Trajectory, np.ndarray]:
    """Nearest ground-truth pose per frame within ``max_dt`` s.

    Returns (per-frame trajectory, keep mask over the frames). ``mode="trim"``
    drops leading / trailing frames outside the ground truth's time range;
    any other uncovered frame raises GroundTruthError.
    """
    keep = np.ones(len(frame_ts), dtype=bool)
    if mode == "trim":
        keep = (frame_ts >= gt.timestamps[0] - max_dt) & (frame_ts <= gt.timestamps[-1] + max_dt)
        if not np.any(keep):
            raise GroundTruthError(
                f"ground truth {source} (t={gt.timestamps[0]:.3f}..{gt.timestamps[-1]:.3f}) "
                f"overlaps none of the frames (t={frame_ts[0]:.3f}..{frame_ts[-1]:.3f})"
            )
    ts = frame_ts[keep]
    idx, covered = gt.match(ts, max_dt)
    if not np.all(covered):
        j = int(np.flatnonzero(~covered)[0])
        frame_no = int(np.flatnonzero(keep)[j])
        gap = abs(gt.timestamps[idx[j]] - ts[j])
        fix = (
            "pass gt_mode='trim' to drop frames outside the ground truth, "
            "gt_max_dt=... to widen the tolerance, or gt_mode='ignore'"
        )
        raise GroundTruthError(
            f"ground truth {source} does not cover the frames: {int(np.sum(~covered))} of "
            f"{len(ts)} frames have no pose within {max_dt} s (first: frame {frame_no}, "
            f"t={ts[j]:.6f}, nearest pose {gap:.3f} s away); {fix}"
        )
    return Trajectory(ts, gt.poses[idx]), keep
