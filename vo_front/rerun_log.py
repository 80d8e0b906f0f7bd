"""Rerun recording of a run: an observer of `FrameResult` writing one ``.rrd`` file.

What the recording holds (timelines ``frame`` (sequence) and ``time`` (seconds)):

==============================  ===========================================================
``world``                       view coordinates RDF (x right, y down, z forward)
``world/camera``                Transform3D: the current world_T_camera pose
``world/camera/image``          Pinhole (the camera's K, frustum in 3-D) + JPEG frame
``world/camera/image/tracks``   Points2D, green = tracked, blue = new this frame
``world/camera/image/ended``    Points2D of tracks ended this frame: red = occluded (OCL),
                                magenta = RANSAC outlier, orange = low confidence / FB
                                failure, grey = left the image / invalid / reset
``world/camera/image/tails``    LineStrips2D, each track's last ``tail_length`` positions
``world/trajectory/<block>``    LineStrips3D of the estimated camera centres, in blocks of
                                ``trajectory_block`` frames (each block's strip grows until
                                it is full, so a frame costs O(block), not O(frames so far))
``world/trajectory_smoothed``   LineStrips3D, the final smoothed trajectory (static, when
                                the run completes)
``world/keyframes/<block>``     Points3D of the keyframe camera centres (blocks as above)
``world/landmarks``             Points3D of the triangulated landmarks
``world/ground_truth``          LineStrips3D, ground truth Sim(3)-aligned onto the estimate
                                (static, written on close when ground truth was given)
``metrics/*``                   Scalars: tracks, tracked, new, ended, inliers, inlier_ratio
``timings/*``                   Scalars: per-stage milliseconds (prepare, track, ...)
``log``                         TextLog: the front-end's messages (lost tracking, skips)
==============================  ===========================================================

The file sink writes as it goes (flushed every ``flush_every`` frames) and `close` writes
the footer; a run that dies early still leaves a file ``RrdReader(...).stream()`` reads.
Nothing here opens a viewer or a network port, so it is safe under ``CI=true``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from geometry.camera import Camera
from vo_front.frontend import FrameResult
from vo_front.tracks import EndReason

__all__ = ["RerunConfig", "RerunLogger"]

_TRACKED = (40, 200, 40)
_NEW = (40, 150, 255)
_ENDED = {
    EndReason.OCCLUDED: (230, 30, 30),
    EndReason.OUTLIER: (230, 0, 230),
    EndReason.LOW_CONFIDENCE: (255, 150, 0),
    EndReason.FB_FAILED: (255, 150, 0),
}
_ENDED_OTHER = (150, 150, 150)


@dataclass
class RerunConfig:
    """What the logger writes."""

    jpeg_quality: int = 80
    log_image: bool = True
    tail_length: int = 8  # positions per track tail
    point_radius: float = 2.0
    trajectory_block: int = 100  # camera centres per world/trajectory/<block> strip
    flush_every: int = 10  # frames


def _pad_tails(tails: list[np.ndarray], length: int) -> np.ndarray:
    """(K, L, 2) array of the tails with >= 2 points, each front-padded with its oldest point.

    Equal-length strips take rerun's fast numpy path (a list of ragged arrays is converted
    strip by strip, ~20 ms for 500 tracks); repeated points do not change the drawing.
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


class RerunLogger:
    """Writes FrameResults into ``path`` (.rrd) through its own `rr.RecordingStream`."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        camera: Camera,
        config: RerunConfig | None = None,
        *,
        application_id: str = "vo_front",
        recording_name: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.camera = camera
        self.config = config or RerunConfig()
        self.rec = rr.RecordingStream(application_id)
        self.rec.save(str(self.path))
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self._traj = _Blocks("world/trajectory", self.config.trajectory_block)
        self._kfs = _Blocks("world/keyframes", self.config.trajectory_block)
        self._est: dict[int, np.ndarray] = {}  # frame -> camera centre
        self._gt: dict[int, np.ndarray] = {}
        self._frames = 0
        self._closed = False
        self._log_static()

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
            static=True,
        )

    # ------------------------------------------------------------------ per frame
    def on_frame(
        self,
        result: FrameResult,
        gt_pose: np.ndarray | None = None,
        image: np.ndarray | None = None,
    ) -> None:
        """Log one frame; ``image`` (grey or BGR) replaces ``result.image`` when given."""
        if self._closed:
            return
        rec, cfg = self.rec, self.config
        rec.set_time("frame", sequence=int(result.index))
        rec.set_time("time", duration=float(result.timestamp))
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
        colors = np.where(tr.is_new[:, None], _NEW, _TRACKED).astype(np.uint8)
        rec.log(
            "world/camera/image/tracks",
            rr.Points2D(tr.pixels, colors=colors, radii=cfg.point_radius),
        )
        ended = result.ended
        ecol = np.array([_ENDED.get(r, _ENDED_OTHER) for r in ended.reason.tolist()], np.uint8)
        rec.log(
            "world/camera/image/ended",
            rr.Points2D(ended.pixels, colors=ecol.reshape(-1, 3), radii=cfg.point_radius * 1.5),
        )
        tails = _pad_tails(result.tails, cfg.tail_length)
        rec.log("world/camera/image/tails", rr.LineStrips2D(tails, colors=[_TRACKED], radii=0.5))

        if result.pose is not None and np.isfinite(result.pose).all():
            pose = np.asarray(result.pose, np.float64)
            rec.log(
                "world/camera",
                rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]),
            )
            self._est[result.index] = pose[:3, 3].copy()
            if gt_pose is not None and np.isfinite(gt_pose).all():
                self._gt[result.index] = np.asarray(gt_pose, np.float64)[:3, 3].copy()
            path, strip = self._traj.add(pose[:3, 3])
            rec.log(path, rr.LineStrips3D([strip], colors=[(255, 200, 0)]))
            if result.is_keyframe:
                path, pts = self._kfs.add(pose[:3, 3])
                rec.log(path, rr.Points3D(pts, colors=[(255, 200, 0)], radii=0.01))
        if len(result.landmarks):
            rec.log(
                "world/landmarks",
                rr.Points3D(result.landmarks, colors=[(180, 180, 255)], radii=0.005),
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
            rec.log(f"timings/{stage}", rr.Scalars(float(ms)))

        self._frames += 1
        if self._frames % cfg.flush_every == 0:
            rec.flush()

    # ------------------------------------------------------------------ end
    def _log_ground_truth(self) -> None:
        common = sorted(set(self._est) & set(self._gt))
        if len(common) < 3:
            return
        from geometry.metrics import umeyama_alignment

        est = np.array([self._est[i] for i in common])
        gt = np.array([self._gt[i] for i in common])
        try:
            # Fit gt -> est so the ground truth is drawn in the estimate's frame and scale.
            s, R, t = umeyama_alignment(gt, est, with_scale=True)
        except (ValueError, np.linalg.LinAlgError):
            return
        aligned = (s * (R @ gt.T)).T + t
        self.rec.log(
            "world/ground_truth",
            rr.LineStrips3D([aligned], colors=[(255, 255, 255)], radii=0.003),
            static=True,
        )

    def finalize(self, trajectory) -> None:
        """Log the final smoothed trajectory (static ``world/trajectory_smoothed``)."""
        if self._closed or len(trajectory) == 0:
            return
        self.rec.log(
            "world/trajectory_smoothed",
            rr.LineStrips3D([trajectory.positions], colors=[(0, 220, 220)], radii=0.004),
            static=True,
        )

    def close(self, partial: bool = False) -> None:
        """Write the aligned ground truth (when known), flush and finish the file."""
        if self._closed:
            return
        self._closed = True
        try:
            self._log_ground_truth()
        finally:
            self.rec.flush()
            self.rec.disconnect()
