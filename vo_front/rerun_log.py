"""Rerun recording of a run: an observer of `FrameResult` writing an ``.rrd`` file, and
optionally streaming to a running viewer (``connect``) or serving rerun's web viewer
(``serve``).

What the recording holds (timelines ``frame`` (sequence, the default in the blueprint) and
``time``: a timestamp when the sequence's times are Unix times, else a duration since 0):

==============================  ===========================================================
``world``                       view coordinates RDF (x right, y down, z forward)
``world/camera``                Transform3D: the current world_T_camera pose
``world/camera/image``          Pinhole (the camera's K, frustum in 3-D) + JPEG frame, and
                                the annotation context naming the point classes
``world/camera/image/tracks``   Points2D of the live tracks, class ``tracked`` or ``new``
``world/camera/image/ended``    Points2D of tracks ended this frame, class ``ended: <why>``
                                (occluded, outlier, low confidence, ...)
``world/camera/image/tails``    LineStrips2D, each track's last ``tail_length`` positions
``world/trajectory/<block>``    LineStrips3D of the estimated camera centres, in blocks of
                                ``trajectory_block`` frames (each block's strip grows until
                                it is full, so a frame costs O(block), not O(frames so far))
``world/trajectory_smoothed``   LineStrips3D, the final smoothed trajectory (static, when
                                the run completes)
``world/keyframes/<block>``     Points3D of the keyframe camera centres (blocks as above)
``world/landmarks``             Points3D of the triangulated landmarks near the trajectory
``world/ground_truth``          LineStrips3D, ground truth Sim(3)-aligned onto the estimate
                                (static, written on close when ground truth was given)
``metrics/*``                   Scalars: tracks, tracked, new, ended, inliers, inlier_ratio
``timings/*``                   Scalars: per-stage milliseconds (prepare, track, ...)
``log``                         TextLog: the front-end's messages (lost tracking, skips)
==============================  ===========================================================

Points outside the image are left out of the 2-D entities (tails are clamped to its
border), and landmarks farther from the trajectory's bounding box than ``landmark_margin``
times the larger of its diagonal and the landmarks' median distance to the camera are
left out of ``world/landmarks``, so a few far points do not shrink the 3-D view. The
recording carries a blueprint (`blueprint`): the image with its tracks beside the 3-D
view, a plot of the track counts, one of the inlier ratio, one of the stage timings, and
the text log.

Memory stays bounded however long the run: the file is written without rerun's footer
(the footer's chunk manifest is kept in memory until the end; ``rerun rrd optimize
recording.rrd -o indexed.rrd`` adds one), the ground truth pairs kept for the final
alignment are thinned to at most ``ground_truth_samples``, and ``--serve``'s relay keeps
at most ``serve_memory_limit`` for viewers that connect late (static data stays).

The file sink writes as it goes (flushed every ``flush_every`` frames) so a run that dies
early still leaves a file ``RrdReader(...).stream()`` reads. Without ``connect`` and
``serve`` nothing opens a network port, so it is safe under ``CI=true``.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

# The footer-less file sink warns on every open; only that warning is silenced (a RUST_LOG
# of the user's wins, and this has no effect once rerun was imported elsewhere).
os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")

import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

from geometry.camera import Camera  # noqa: E402
from vo_front.frontend import FrameResult  # noqa: E402
from vo_front.tracks import EndReason  # noqa: E402

__all__ = ["DEFAULT_VIEWER", "RerunConfig", "RerunLogger", "blueprint", "viewer_url"]

DEFAULT_VIEWER = "rerun+http://127.0.0.1:9876/relay"  # rerun's own default
_SERVE_PORT, _WEB_PORT = 9876, 9090  # rerun's defaults; a free port when taken
_UNIX_TIME = 1e8  # seconds: timestamps above this are Unix times (after 1973)

# Point classes of the annotation context (id, label, colour).
_CLASSES = (
    (0, "tracked", (40, 200, 40)),
    (1, "new", (40, 150, 255)),
    (2, "ended: occluded", (230, 30, 30)),
    (3, "ended: outlier", (230, 0, 230)),
    (4, "ended: low confidence", (255, 150, 0)),
    (5, "ended: forward-backward check", (200, 120, 0)),
    (6, "ended: invalid", (150, 150, 150)),
    (7, "ended: left the image", (150, 150, 150)),
    (8, "ended: reset", (110, 110, 110)),
)
_ENDED_CLASS = {
    EndReason.OCCLUDED: 2,
    EndReason.OUTLIER: 3,
    EndReason.LOW_CONFIDENCE: 4,
    EndReason.FB_FAILED: 5,
    EndReason.INVALID: 6,
    EndReason.LEFT_IMAGE: 7,
    EndReason.RESET: 8,
}
# 3-D colours that read on both the light and the dark theme.
_ESTIMATE = (255, 140, 0)
_SMOOTHED = (0, 160, 90)
_GROUND_TRUTH = (40, 90, 230)
_LANDMARK = (128, 128, 128)
_COUNT_SERIES = {
    "tracks": (90, 90, 90),
    "tracked": (40, 200, 40),
    "new": (40, 150, 255),
    "ended": (230, 30, 30),
    "inliers": (150, 60, 200),
    "inlier_ratio": (150, 60, 200),
}


@dataclass
class RerunConfig:
    """What the logger writes."""

    jpeg_quality: int = 80
    log_image: bool = True
    tail_length: int = 8  # positions per track tail
    point_radius: float = 2.0  # image pixels
    line_width: float = 2.0  # UI points, trajectories and ground truth
    trajectory_block: int = 100  # camera centres per world/trajectory/<block> strip
    landmark_margin: float = 2.0  # see the module docstring
    ground_truth_samples: int = 4096  # (estimate, ground truth) pairs kept for the alignment
    flush_every: int = 10  # frames
    serve_memory_limit: str = "512MiB"  # what serve's relay keeps for late viewers


def viewer_url(addr: str | None = None) -> str:
    """rerun's gRPC URL for ``addr``: a port, ``HOST:PORT``, a ``rerun+http://`` URL, or
    None / "" for rerun's default viewer on this machine."""
    addr = (addr or "").strip()
    if not addr:
        return DEFAULT_VIEWER
    if "://" in addr:
        return addr
    if addr.isdigit():
        return f"rerun+http://127.0.0.1:{addr}/relay"
    return f"rerun+http://{addr}/relay"


def _unreachable(url: str, timeout: float = 1.0) -> str | None:
    """Why nothing accepts a TCP connection at ``url``'s host and port (None: something does)."""
    try:
        parts = urlsplit(url)
        host = parts.hostname or "127.0.0.1"
        port = parts.port or (443 if parts.scheme in ("rerun", "rerun+https") else 80)
    except ValueError as exc:
        return f"not an address ({exc})"
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


def _free_port(preferred: int) -> int:
    """``preferred`` when nothing listens there on this machine, else a free port."""
    for port in (preferred, 0):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise OSError("no free port")


def blueprint() -> rrb.Blueprint:
    """The recording's layout: image + tracks | 3-D view, the three plots, the text log."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(name="image and tracks", origin="/world/camera/image"),
                rrb.Spatial3DView(name="trajectory", origin="/world"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="tracks",
                    origin="/metrics",
                    contents=["+ $origin/**", "- /metrics/inlier_ratio"],
                ),
                rrb.TimeSeriesView(
                    name="inlier ratio",
                    origin="/metrics/inlier_ratio",
                    axis_y=rrb.ScalarAxis(range=(0.0, 1.0)),
                ),
                rrb.TimeSeriesView(name="stage timings (ms)", origin="/timings"),
                column_shares=[2, 1, 2],
            ),
            rrb.TextLogView(name="log", origin="/log"),
            row_shares=[5, 3, 2],
        ),
        rrb.TimePanel(timeline="frame"),
        collapse_panels=False,
    )


def _pad_tails(tails: list[np.ndarray], length: int) -> np.ndarray:
    """(K, L, 2) array of the tails with >= 2 points, each front-padded with its oldest point.

    Equal-length strips take rerun's fast numpy path (a list of ragged arrays is converted
    strip by strip); repeated points do not change the drawing.
    """
    tails = [t[-length:] for t in tails if len(t) >= 2]
    if not tails:
        return np.zeros((0, 2, 2), np.float32)
    n = max(len(t) for t in tails)
    out = np.empty((len(tails), n, 2), np.float32)
    for i, t in enumerate(tails):
        out[i, n - len(t) :] = t
        out[i, : n - len(t)] = t[0]
    return out


def _inside(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    """Mask of the finite pixel positions inside the image (pixel centres at integers)."""
    x, y = pixels[:, 0], pixels[:, 1]
    with np.errstate(invalid="ignore"):
        return (x >= -0.5) & (x <= width - 0.5) & (y >= -0.5) & (y <= height - 0.5)


class _Blocks:
    """Points split into numbered entities of at most ``size`` points (bounded per-frame cost).

    A new block starts with the last point of the previous one, so strips stay connected.
    """

    def __init__(self, prefix: str, size: int) -> None:
        self.prefix, self.size = prefix, max(int(size), 2)
        self.index, self.points = 0, []

    def add(self, point: np.ndarray) -> tuple[str, np.ndarray]:
        if len(self.points) >= self.size:
            self.index += 1
            self.points = self.points[-1:]
        self.points.append(np.asarray(point, np.float64).copy())
        return f"{self.prefix}/{self.index:05d}", np.array(self.points)


class _Thinned:
    """At most ``capacity`` rows spread over the whole run: when full, every other row is
    dropped and from then on only every 2nd (4th, ...) new row is kept."""

    def __init__(self, capacity: int, shape: tuple[int, ...]) -> None:
        self.rows = np.empty((max(int(capacity), 4), *shape))
        self.count, self.stride, self.seen = 0, 1, 0

    def add(self, row: np.ndarray) -> None:
        if self.seen % self.stride == 0:
            if self.count == len(self.rows):
                half = self.count // 2
                self.rows[:half] = self.rows[: 2 * half : 2]
                self.count, self.stride = half, 2 * self.stride
            if self.seen % self.stride == 0:
                self.rows[self.count] = row
                self.count += 1
        self.seen += 1

    def __len__(self) -> int:
        return self.count

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        return np.asarray(self.rows[: self.count], dtype=dtype)


class RerunLogger:
    """Writes FrameResults into ``path`` (.rrd) through its own `rr.RecordingStream`.

    ``connect``: also stream to the viewer at this address (see `viewer_url`); when nothing
    listens there, a note says so and only the file is written. ``serve``: host a relay in
    this process and open rerun's web viewer on it (`web_url`); the relay lives until
    `shutdown` (`close` finishes the recording but keeps it serving). Notes (a viewer that
    is not there, or went away) go to `notes` and to ``on_note`` when given, once each.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        camera: Camera,
        config: RerunConfig | None = None,
        *,
        connect: str | None = None,
        serve: bool = False,
        application_id: str = "vo_front",
        recording_name: str | None = None,
        on_note: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path) if path is not None else None
        self.camera = camera
        self.config = config or RerunConfig()
        self.notes: list[str] = []
        self._on_note = on_note
        self._flush_failed = False
        self.viewer: str | None = None  # the viewer streamed to
        self.web_url: str | None = None  # the web viewer served
        self.rec = rr.RecordingStream(application_id)
        sinks: list = []
        if self.path is not None:
            sinks.append(rr.FileSink(str(self.path), write_footer=False))
        if connect is not None:
            url = viewer_url(connect)
            why = _unreachable(url)
            if why is None:
                sinks.append(rr.GrpcSink(url))
                self.viewer = url
            else:
                where = f"the recording goes to {self.path} only" if self.path else "not logged"
                self._note(f"--connect {url}: no viewer there ({why}); {where}")
        relay = None
        if serve:
            relay = rr.RelayServerSink(
                port=_free_port(_SERVE_PORT), server_memory_limit=self.config.serve_memory_limit
            )
            sinks.append(relay)
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        if relay is not None:
            port = _free_port(_WEB_PORT)
            rr.serve_web_viewer(web_port=port, open_browser=True, connect_to=relay.uri)
            self.web_url = f"http://127.0.0.1:{port}/?url={quote(relay.uri, safe=':/')}"
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self._traj = _Blocks("world/trajectory", self.config.trajectory_block)
        self._kfs = _Blocks("world/keyframes", self.config.trajectory_block)
        self._gt = _Thinned(self.config.ground_truth_samples, (2, 3))  # estimate, truth
        self._lo = np.full(3, np.inf)  # bounding box of the camera centres so far
        self._hi = np.full(3, -np.inf)
        self._unix_time: bool | None = None  # decided at the first frame
        self._stages: set[str] = set()
        self._frames = 0
        self._closed = False
        self._log_static()

    @property
    def serving(self) -> bool:
        """Whether the recording is also served to rerun's web viewer (``--serve``)."""
        return self.web_url is not None

    def _log_static(self) -> None:
        rec, cam = self.rec, self.camera
        rec.log("world", rr.ViewCoordinates.RDF, static=True)
        rec.log(
            "world/camera/image",
            rr.Pinhole(
                image_from_camera=cam.K,
                resolution=[cam.width, cam.height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.5,
            ),
            rr.AnnotationContext(
                [rr.AnnotationInfo(id=i, label=label, color=c) for i, label, c in _CLASSES]
            ),
            static=True,
        )
        for name, color in _COUNT_SERIES.items():
            series = rr.SeriesLines(names=name.replace("_", " "), colors=[color], widths=1.5)
            rec.log(f"metrics/{name}", series, static=True)

    # ------------------------------------------------------------------ per frame
    def _set_time(self, index: int, timestamp: float) -> None:
        rec = self.rec
        rec.set_time("frame", sequence=int(index))
        if not np.isfinite(timestamp):
            return
        if self._unix_time is None:
            self._unix_time = timestamp >= _UNIX_TIME
        if self._unix_time:
            rec.set_time("time", timestamp=float(timestamp))
        else:
            rec.set_time("time", duration=float(timestamp))

    def on_frame(
        self,
        result: FrameResult,
        gt_pose: np.ndarray | None = None,
        image: np.ndarray | None = None,
    ) -> None:
        """Log one frame; ``image`` (grey or BGR) replaces ``result.image`` when given."""
        if self._closed:
            return
        rec, cfg, cam = self.rec, self.config, self.camera
        self._set_time(result.index, float(result.timestamp))
        if result.message:
            level = rr.TextLogLevel.WARN if result.skipped else rr.TextLogLevel.INFO
            rec.log("log", rr.TextLog(f"[{result.state}] {result.message}", level=level))
        if result.skipped:
            return

        img = image if image is not None else result.image
        if cfg.log_image and img is not None:
            if img.ndim == 3:
                img = img[:, :, ::-1]  # BGR -> RGB
            rec.log("world/camera/image", rr.Image(img).compress(jpeg_quality=cfg.jpeg_quality))

        tr = result.tracks
        keep = _inside(tr.pixels, cam.width, cam.height)
        rec.log(
            "world/camera/image/tracks",
            rr.Points2D(
                tr.pixels[keep],
                class_ids=tr.is_new[keep].astype(np.uint16),
                radii=cfg.point_radius,
            ),
        )
        ended = result.ended
        keep = _inside(ended.pixels, cam.width, cam.height)
        classes = np.array([_ENDED_CLASS.get(r, 6) for r in ended.reason.tolist()], np.uint16)
        rec.log(
            "world/camera/image/ended",
            rr.Points2D(ended.pixels[keep], class_ids=classes[keep], radii=cfg.point_radius * 1.5),
        )
        tails = _pad_tails(result.tails, cfg.tail_length)
        np.clip(tails[..., 0], -0.5, cam.width - 0.5, out=tails[..., 0])
        np.clip(tails[..., 1], -0.5, cam.height - 0.5, out=tails[..., 1])
        rec.log("world/camera/image/tails", rr.LineStrips2D(tails, class_ids=0, radii=0.5))

        centre = None
        if result.pose is not None and np.isfinite(result.pose).all():
            pose = np.asarray(result.pose, np.float64)
            centre = pose[:3, 3].copy()
            rec.log("world/camera", rr.Transform3D(translation=centre, mat3x3=pose[:3, :3]))
            self._lo, self._hi = np.minimum(self._lo, centre), np.maximum(self._hi, centre)
            if gt_pose is not None and np.isfinite(gt_pose).all():
                self._gt.add((centre, np.asarray(gt_pose, np.float64)[:3, 3]))
            width = rr.Radius.ui_points(cfg.line_width)
            path, strip = self._traj.add(centre)
            rec.log(path, rr.LineStrips3D([strip], colors=[_ESTIMATE], radii=width))
            if result.is_keyframe:
                path, pts = self._kfs.add(centre)
                rec.log(path, rr.Points3D(pts, colors=[_ESTIMATE], radii=2 * width))
        landmarks = self._near_landmarks(result.landmarks, centre)
        if landmarks is not None:
            rec.log(
                "world/landmarks",
                rr.Points3D(landmarks, colors=[_LANDMARK], radii=rr.Radius.ui_points(1.5)),
            )

        n_new = int(np.count_nonzero(tr.is_new))
        scalars = {
            "metrics/tracks": len(tr),
            "metrics/tracked": len(tr) - n_new,
            "metrics/new": n_new,
            "metrics/ended": len(ended),
            "metrics/inliers": result.num_inliers,
            "metrics/inlier_ratio": result.inlier_ratio,
        }
        for name, value in scalars.items():
            rec.log(name, rr.Scalars(float(value)))
        for stage, ms in result.timings_ms.items():
            if stage not in self._stages:  # name the series once, so the legend reads
                self._stages.add(stage)
                rec.log(f"timings/{stage}", rr.SeriesLines(names=stage), static=True)
            rec.log(f"timings/{stage}", rr.Scalars(float(ms)))

        self._frames += 1
        if self._frames % cfg.flush_every == 0:
            self._flush()

    def _near_landmarks(self, points: np.ndarray, centre: np.ndarray | None) -> np.ndarray | None:
        """The finite landmarks within the margin around the trajectory (None: none to log)."""
        if len(points) == 0 or not np.isfinite(self._lo).all():
            return None
        pts = np.asarray(points, np.float64)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            return None
        if centre is None:
            centre = 0.5 * (self._lo + self._hi)
        depth = float(np.median(np.linalg.norm(pts - centre, axis=1)))
        diag = float(np.linalg.norm(self._hi - self._lo))
        margin = self.config.landmark_margin * max(diag, depth)
        near = np.all((pts >= self._lo - margin) & (pts <= self._hi + margin), axis=1)
        return pts[near]

    def _note(self, text: str) -> None:
        self.notes.append(text)
        if self._on_note is not None:
            self._on_note(text)

    def _flush(self) -> None:
        try:
            self.rec.flush(timeout_sec=5.0)
        except RuntimeError as exc:  # a viewer that went away; the file is written anyway
            if not self._flush_failed:
                self._flush_failed = True
                self._note(f"the viewer stopped taking the recording ({exc}); the file goes on")

    # ------------------------------------------------------------------ end
    def _log_ground_truth(self) -> None:
        if len(self._gt) < 3:
            return
        from geometry.metrics import umeyama_alignment

        pairs = np.asarray(self._gt)
        est, gt = pairs[:, 0], pairs[:, 1]
        try:
            # Fit gt -> est so the ground truth is drawn in the estimate's frame and scale.
            s, R, t = umeyama_alignment(gt, est, with_scale=True)
        except (ValueError, np.linalg.LinAlgError):
            return
        aligned = (s * (R @ gt.T)).T + t
        self.rec.log(
            "world/ground_truth",
            rr.LineStrips3D(
                [aligned],
                colors=[_GROUND_TRUTH],
                radii=rr.Radius.ui_points(self.config.line_width),
            ),
            static=True,
        )

    def finalize(self, trajectory) -> None:
        """Log the final smoothed trajectory (static ``world/trajectory_smoothed``)."""
        if self._closed or len(trajectory) == 0:
            return
        self.rec.log(
            "world/trajectory_smoothed",
            rr.LineStrips3D(
                [trajectory.positions],
                colors=[_SMOOTHED],
                radii=rr.Radius.ui_points(self.config.line_width),
            ),
            static=True,
        )

    def close(self, partial: bool = False) -> None:
        """Write the aligned ground truth (when known) and flush; the file is then complete.
        A serving logger keeps its relay up until `shutdown`."""
        if self._closed:
            return
        self._closed = True
        try:
            self._log_ground_truth()
        finally:
            self._flush()
            if not self.serving:
                self.rec.disconnect()

    def shutdown(self) -> None:
        """Close the recording and every sink (stops serving)."""
        self.close()
        self.rec.disconnect()
