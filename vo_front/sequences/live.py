"""Live input: frames from an OpenCV capture (a camera, a stream, a video file).

`LiveSource` reads any capture object with ``read()``, ``isOpened()`` and ``release()``
(a ``cv2.VideoCapture``, or a fake) in a grabber thread of its own, and hands the run
loop one frame at a time with `LiveSource.next`:

- real-time (``realtime=True``): the grabber keeps only the newest frame; a frame that
  arrives before the loop took the one before replaces it and counts in ``dropped``.
- offline (``realtime=False``): the grabber waits while its small buffer is full, so
  every frame is handed on.

Timestamps are the capture time (``time.monotonic()`` seconds when ``read()`` returned),
or ``index / fps`` where ``fps`` is given (a file read offline); either way strictly
increasing. `open_camera` opens a device index, a stream URL or a video file.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Protocol
from urllib.parse import urlparse

import cv2
import numpy as np

from geometry.camera import Camera
from geometry.native_output import silenced
from vo_front.errors import CalibrationError, SequenceError
from vo_front.sequences.base import Frame, to_grey

__all__ = [
    "Capture",
    "LiveFrameError",
    "LiveSource",
    "PacedCapture",
    "open_camera",
    "parse_camera",
]

MIN_STEP_S = 1e-6  # least gap between two timestamps (the TUM files print 6 decimals)
OFFLINE_BUFFER = 4  # frames the grabber decodes ahead in offline mode
POLL_S = 0.05  # how often a waiting `next` asks its ``stop`` callback
JOIN_S = 2.0  # how long `close` waits for the grabber (a hung stream is left behind)
FALLBACK_FPS = 30.0  # pace of a file played in real time that does not store its rate


class Capture(Protocol):
    """What `LiveSource` reads: the part of ``cv2.VideoCapture`` it uses."""

    def read(self) -> tuple[bool, np.ndarray | None]: ...

    def isOpened(self) -> bool: ...  # noqa: N802 (OpenCV's name)

    def release(self) -> None: ...


class LiveFrameError(SequenceError):
    """A frame the capture delivered that the run cannot use (wrong size or pixel type)."""

    def __init__(self, message: str, index: int, timestamp: float) -> None:
        super().__init__(message)
        self.index = index
        self.timestamp = timestamp


class LiveSource:
    """Frames of a capture read in a grabber thread; ``next()`` waits for the next one.

    ``camera`` is the calibration; every frame must have its size. ``name`` names the
    source in messages and outputs. ``fps``: timestamps are ``index / fps`` instead of
    the capture time. ``frame_count``: the frames the source holds, where known (a file).
    The first frame is read before the constructor returns, so a capture that opens but
    delivers nothing, or frames of another size than ``camera``, fail here; the grabber
    starts with the first `next`.

    ``dropped`` counts the frames replaced unseen (real-time), ``delivered`` the frames
    read from the capture, ``error`` says why the stream ended if the capture raised.
    ``close()`` stops the grabber and releases the capture (the grabber does it at the
    end of the stream, too).
    """

    def __init__(
        self,
        capture: Capture,
        camera: Camera,
        *,
        name: str = "camera",
        realtime: bool = True,
        fps: float | None = None,
        frame_count: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.capture = capture
        self.camera = camera
        self.name = name
        self.realtime = bool(realtime)
        self.fps = fps if fps is not None and math.isfinite(fps) and fps > 0 else None
        self.frame_count = frame_count
        self.dropped = 0
        self.delivered = 0
        self.error: str | None = None
        self._clock = clock
        self._last_t = -math.inf
        self._buf: deque[Frame | LiveFrameError] = deque()
        self._capacity = 1 if self.realtime else OFFLINE_BUFFER
        self._cond = threading.Condition()
        self._stopping = False
        self._ended = False
        if not capture.isOpened():
            raise SequenceError(f"{name} is not open")
        first = self._read()
        if not isinstance(first, Frame):
            capture.release()
            if first is None:
                why = f" ({self.error})" if self.error else ""
                raise SequenceError(f"{name} opened but delivered no frame{why}")
            raise CalibrationError(f"{name}: {first}; fix --calib (width, height, fx, fy, cx, cy)")
        self._buf.append(first)
        self._thread = threading.Thread(target=self._grab, name=f"grab {name}", daemon=True)

    @property
    def ended(self) -> bool:
        """True once the stream has ended and every frame it delivered has been taken."""
        with self._cond:
            return self._ended and not self._buf

    def _stamp(self, index: int) -> float:
        t = index / self.fps if self.fps is not None else float(self._clock())
        t = max(t, self._last_t + MIN_STEP_S)
        self._last_t = t
        return t

    def _read(self) -> Frame | LiveFrameError | None:
        """One frame from the capture; None at the end of the stream."""
        try:
            ok, img = self.capture.read()
        except Exception as exc:  # a backend failing mid-stream ends the stream, not the run
            self.error = f"{type(exc).__name__}: {exc}"
            return None
        if not ok or img is None:
            return None
        index = self.delivered
        self.delivered += 1
        t = self._stamp(index)
        img = np.asarray(img)
        if img.dtype != np.uint8 or img.ndim not in (2, 3):
            return LiveFrameError(f"frames are {img.dtype} {img.shape}, expected 8-bit", index, t)
        grey = to_grey(img)
        h, w = grey.shape
        if (w, h) != self.camera.size:
            return LiveFrameError(
                f"the frame is {w}x{h} but the calibration says "
                f"{self.camera.width}x{self.camera.height}",
                index,
                t,
            )
        return Frame(index, t, grey, Path(self.name))

    def _grab(self) -> None:
        try:
            while not self._stopping:
                item = self._read()
                if item is None:
                    break
                with self._cond:
                    while not self.realtime and len(self._buf) >= self._capacity:
                        if self._stopping:
                            break
                        self._cond.wait()
                    if self._stopping:
                        break
                    if self.realtime and self._buf:
                        self._buf.popleft()
                        self.dropped += 1
                    self._buf.append(item)
                    self._cond.notify_all()
        finally:
            with self._cond:
                self._ended = True
                self._cond.notify_all()
            self.capture.release()

    def next(self, stop: Callable[[], bool] | None = None) -> Frame | LiveFrameError | None:
        """The next frame (real-time: the newest), waiting for it.

        A `LiveFrameError` stands for a frame that cannot be used (skip it). None at the
        end of the stream, or as soon as ``stop()`` turns true while waiting.
        """
        if not self._thread.is_alive() and not self._ended and not self._stopping:
            self._thread.start()
        with self._cond:
            while not self._buf:
                if self._ended or (stop is not None and stop()):
                    return None
                self._cond.wait(POLL_S)
            item = self._buf.popleft()
            self._cond.notify_all()
            return item

    def __iter__(self) -> Iterator[Frame | LiveFrameError]:
        while (item := self.next()) is not None:
            yield item

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=JOIN_S)
        elif not self._ended:  # never started: the capture is still ours to release
            self._ended = True
            self.capture.release()

    def __enter__(self) -> LiveSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        mode = "real-time" if self.realtime else "offline"
        return (
            f"LiveSource({self.name!r}, {mode}, {self.camera.width}x{self.camera.height}, "
            f"{self.delivered} frames read, {self.dropped} dropped)"
        )


class PacedCapture:
    """``capture`` read no faster than ``fps`` frames a second, as a camera delivers it:
    a frame is handed out no earlier than 1 / fps after the one before. A pause of the
    reader (the first frame is read at open, the next ones once the run starts) is not
    made up by a burst of frames."""

    def __init__(
        self,
        capture: Capture,
        fps: float,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        self._cap = capture
        self.fps = float(fps)
        self._clock = clock
        self._sleep = sleep
        self._last: float | None = None

    def read(self) -> tuple[bool, np.ndarray | None]:
        now = self._clock()
        due = now if self._last is None else self._last + 1.0 / self.fps
        if now < due:
            self._sleep(due - now)
        self._last = max(due, now)
        return self._cap.read()

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return self._cap.isOpened()

    def release(self) -> None:
        self._cap.release()

    def get(self, prop: int) -> float:
        return self._cap.get(prop)


def parse_camera(spec: str) -> int | str:
    """A device index for ``"0"``, ``"1"``, ...; anything else (URL, file) unchanged."""
    s = str(spec).strip()
    return int(s) if s.isdigit() else s


def _source_name(target: int | str) -> str:
    if isinstance(target, int):
        return f"camera{target}"
    stem = Path(urlparse(target).path if "://" in target else target).stem
    return re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "stream"


def _prop(capture: object, prop: int) -> float:
    get = getattr(capture, "get", None)
    try:
        value = float(get(prop)) if get is not None else math.nan
    except (TypeError, ValueError, cv2.error):
        return math.nan
    return value if math.isfinite(value) else math.nan


def open_camera(
    spec: str,
    camera: Camera,
    *,
    realtime: bool | None = None,
    capture: Capture | None = None,
) -> LiveSource:
    """Open ``spec`` (a device index, a stream URL or a video file) as a `LiveSource`.

    ``realtime`` defaults to True for a device or a stream and False for a file. A file
    read in real time is played at its frame rate (`PacedCapture`) with capture-time
    timestamps; read offline it gets ``index / fps`` timestamps, like `VideoSequence`.
    ``capture`` reads an already made capture object instead of opening ``spec``.
    Raises SequenceError naming ``spec`` when it does not open or delivers no frame.
    """
    target = parse_camera(spec)
    is_file = isinstance(target, str) and Path(target).is_file()
    if isinstance(target, int):
        what = f"camera {target}"
        hint = "no such device, busy, or no permission; pass another index"
    elif is_file:
        what = f"video {target}"
        hint = "corrupt, or a codec OpenCV's FFMPEG lacks; convert it, e.g. to MJPG .avi"
    else:
        what = f"stream {target}"
        hint = "no such file, nothing answering at that address, or a protocol OpenCV lacks"
    rt = (not is_file) if realtime is None else bool(realtime)
    with silenced(2):  # what OpenCV and FFmpeg print (the caller reports failures)
        cap = cv2.VideoCapture(target) if capture is None else capture
        if not cap.isOpened():
            cap.release()
            raise SequenceError(f"--camera {spec}: {what} cannot be opened ({hint})")
        fps = _prop(cap, cv2.CAP_PROP_FPS)  # NaN where unknown
        frame_count = None
        stamp_fps = None
        if is_file:
            n = _prop(cap, cv2.CAP_PROP_FRAME_COUNT)
            frame_count = int(n) if n > 0 else None
            if rt:
                cap = PacedCapture(cap, fps if fps > 0 else FALLBACK_FPS)
            else:
                stamp_fps = fps if fps > 0 else 1.0
        try:
            return LiveSource(
                cap,
                camera,
                name=_source_name(target),
                realtime=rt,
                fps=stamp_fps,
                frame_count=frame_count,
            )
        except SequenceError as exc:
            raise SequenceError(f"--camera {spec}: {what}: {exc}") from None
        except CalibrationError as exc:
            raise CalibrationError(f"--camera {spec}: {exc}") from None
