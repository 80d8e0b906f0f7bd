"""A video file (.mp4, .avi, ...) with ``<stem>.yaml`` or ``camera.yaml`` beside it."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from geometry.camera import Camera
from vo_front.errors import CalibrationError, SequenceError
from vo_front.sequences.base import Sequence, to_bgr, to_grey
from vo_front.sequences.calibration import load_camera_yaml


class VideoSequence(Sequence):
    """Frames decoded lazily from a video; timestamps are index / fps (index if fps unknown)."""

    layout = "video"

    def __init__(self, path: Path, camera: Camera) -> None:
        self.path = Path(path)
        self._cap: cv2.VideoCapture | None = None
        self._pos = -1
        cap = self._open()
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        if n <= 0:  # some containers do not store a count: count by demuxing
            n = 0
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            while cap.grab():
                n += 1
            self._pos = -1
        if n == 0:
            raise SequenceError(f"video {self.path} holds no frames (empty or unreadable)")
        self.fps = fps if math.isfinite(fps) and fps > 0 else None
        ts = np.arange(n, dtype=np.float64)
        super().__init__(self.path.stem, self.path.parent, camera, ts / (self.fps or 1.0))
        first = self._read_image(0, False)
        h, w = first.shape[:2]
        if (w, h) != camera.size:
            raise CalibrationError(
                f"camera calibration for {self.path} says {camera.width}x{camera.height} but "
                f"the video is {w}x{h}; fix width/height (and scale fx, fy, cx, cy)"
            )

    def _open(self) -> cv2.VideoCapture:
        if self._cap is None:
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise SequenceError(
                    f"video {self.path} cannot be opened (corrupt, or a codec OpenCV's FFMPEG "
                    "lacks); convert it, e.g. to MJPG .avi or H.264 .mp4, or extract images"
                )
            self._cap, self._pos = cap, 0
        return self._cap

    def _read_image(self, i: int, color: bool) -> np.ndarray:
        cap = self._open()
        if i != self._pos:
            cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, img = cap.read()
        if not ok or img is None:
            self._pos = -1
            raise SequenceError(
                f"video {self.path}: frame {i} of {len(self)} could not be decoded (file "
                "truncated or corrupt); re-encode the video or use fewer frames"
            )
        self._pos = i + 1
        if img.dtype != np.uint8:
            raise SequenceError(f"video {self.path}: frames are {img.dtype}, expected 8-bit")
        return to_bgr(img) if color else to_grey(img)

    def frame_path(self, i: int) -> Path:
        return self.path

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
        self._cap, self._pos = None, -1


def open_video(path: Path) -> VideoSequence:
    """Open a video with ``<stem>.yaml`` (preferred) or ``camera.yaml`` beside it."""
    for cand in (path.with_suffix(".yaml"), path.parent / "camera.yaml"):
        if cand.is_file():
            return VideoSequence(path, load_camera_yaml(cand))
    raise CalibrationError(
        f"video {path} has no calibration: write {path.with_suffix('.yaml')} or "
        f"{path.parent / 'camera.yaml'} (see docs/data_formats.md)"
    )
