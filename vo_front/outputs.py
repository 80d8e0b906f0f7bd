"""File outputs of a run, each an observer of `FrameResult`.

Every writer appends and flushes per frame, so a run that stops at frame k (Ctrl-C,
an exception, a kill) leaves valid files for frames 0..k-1:

- `TrajectoryWriter`: ``trajectory.txt``, TUM format, one pose per frame with a pose;
  at the end of a completed run `finalize` swaps in the smoothed trajectory (the
  online per-frame poses are kept as ``trajectory.online.txt``).
- `TracksWriter`: ``tracks.csv``, one row per live track per frame
  (``frame,timestamp,id,u,v,x,y,vx,vy,age,status``; status ``new`` | ``tracked``).
- `MetricsWriter`: ``metrics.json``, rewritten atomically every few frames with
  ``"partial": true`` and once more on `close`; with ground truth it adds ATE / RPE
  after Sim(3) alignment.

An observer has ``on_frame(result, gt_pose=None)`` and ``close(partial=False)``;
``finalize(trajectory)`` (optional) receives the final smoothed trajectory before
``close`` when a run completes.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from geometry.so3 import matrix_to_quat
from vo_front.frontend import FrameResult

__all__ = ["MetricsWriter", "Observer", "TracksWriter", "TrajectoryWriter", "compute_metrics"]


class Observer(Protocol):
    def on_frame(self, result: FrameResult, gt_pose: np.ndarray | None = None) -> None: ...

    def close(self, partial: bool = False) -> None: ...


class TrajectoryWriter:
    """Appends ``timestamp tx ty tz qx qy qz qw`` per posed frame (TUM), flushed per line."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._f.write("# timestamp tx ty tz qx qy qz qw\n")
        self._f.flush()
        self._last_t = -math.inf
        self.count = 0

    def on_frame(self, result: FrameResult, gt_pose: np.ndarray | None = None) -> None:
        if result.pose is None or self._f.closed:
            return
        if not result.timestamp > self._last_t:  # TUM readers need increasing timestamps
            return
        pose = np.asarray(result.pose, np.float64)
        if not np.isfinite(pose).all():
            return
        q = matrix_to_quat(pose[:3, :3])
        vals = " ".join(f"{v:.9f}" for v in (*pose[:3, 3], *q))
        self._f.write(f"{result.timestamp:.6f} {vals}\n")
        self._f.flush()
        self._last_t = result.timestamp
        self.count += 1

    def finalize(self, trajectory) -> None:
        """Replace the per-frame (online) poses by the final smoothed ``trajectory``.

        The file is swapped atomically; the online poses stay in ``<name>.online.txt``.
        """
        from geometry.trajectory import write_tum

        if len(trajectory) == 0:
            return
        self.close()
        online = self.path.with_name(self.path.stem + ".online" + self.path.suffix)
        tmp = self.path.with_name(self.path.name + ".tmp")
        write_tum(tmp, trajectory)
        os.replace(self.path, online)
        os.replace(tmp, self.path)

    def close(self, partial: bool = False) -> None:
        if not self._f.closed:
            self._f.close()


class TracksWriter:
    """Appends one CSV row per live track per frame, flushed per frame."""

    HEADER = "frame,timestamp,id,u,v,x,y,vx,vy,age,status"

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._f.write(self.HEADER + "\n")
        self._f.flush()

    def on_frame(self, result: FrameResult, gt_pose: np.ndarray | None = None) -> None:
        if self._f.closed or result.skipped:
            return
        tr = result.tracks
        rows = [
            f"{result.index},{result.timestamp:.6f},{i},{u:.3f},{v:.3f},{x:.6f},{y:.6f},"
            f"{vx:.3f},{vy:.3f},{a},{s}"
            for i, (u, v), (x, y), (vx, vy), a, s in zip(
                tr.ids.tolist(),
                tr.pixels.tolist(),
                tr.normalized.tolist(),
                tr.velocity.tolist(),
                tr.age.tolist(),
                tr.status.tolist(),
                strict=True,
            )
        ]
        if rows:
            self._f.write("\n".join(rows) + "\n")
        self._f.flush()

    def close(self, partial: bool = False) -> None:
        if not self._f.closed:
            self._f.close()


def compute_metrics(
    timestamps: np.ndarray, est_poses: np.ndarray, gt_poses: np.ndarray
) -> dict[str, Any]:
    """ATE RMSE / RPE (delta 1 frame) after Sim(3) alignment, and the GT path length.

    Where the poses cannot be compared the metric keys are None and ``gt_error`` says why.
    """
    from geometry.metrics import (
        absolute_trajectory_error,
        path_length,
        relative_pose_error,
    )
    from geometry.trajectory import Trajectory

    def failed(why: str) -> dict[str, Any]:
        keys = ("ate_rmse", "rpe_trans", "rpe_rot_deg", "path_length")
        return {**dict.fromkeys(keys), "gt_error": why, "gt_frames": len(timestamps)}

    if len(timestamps) < 3:
        return failed(f"only {len(timestamps)} frames with pose and ground truth (need 3)")
    try:
        est = Trajectory(timestamps, est_poses)
        ref = Trajectory(timestamps, gt_poses)
        ate = absolute_trajectory_error(est, ref, align="sim3")
        rpe = relative_pose_error(est, ref, delta=1, align="sim3")
        length = path_length(ref)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return failed(str(exc))
    out = {
        "ate_rmse": ate.rmse,
        "ate_max": ate.max,
        "rpe_trans": rpe.trans_rmse,
        "rpe_rot_deg": rpe.rot_rmse_deg,
        "path_length": length,
        "alignment_scale": ate.scale,
        "gt_frames": len(timestamps),
    }
    if length > 0:
        out["ate_percent_of_path"] = 100.0 * ate.rmse / length
    return out


class MetricsWriter:
    """Accumulates per-frame statistics; writes ``metrics.json`` (atomically)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        extra: dict[str, Any] | None = None,
        every: int = 25,
    ) -> None:
        self.path = Path(path)
        self.extra = dict(extra or {})
        self.every = max(int(every), 1)
        self._t0 = time.perf_counter()
        self._t_last = self._t0
        self.frames = 0
        self.skipped = 0
        self.poses = 0
        self.keyframes = 0
        self._tracks: list[int] = []
        self._tracked: list[int] = []
        self._inlier_ratio: list[float] = []
        self._lengths: list[int] = []  # ages of ended tracks
        self._alive_age: dict[int, int] = {}  # id -> age of tracks alive after the last frame
        self._ended = Counter()
        self._states = Counter()
        self._timings: dict[str, list[float]] = {}
        self._ts: list[float] = []
        self._est: list[np.ndarray] = []
        self._gt: list[np.ndarray] = []
        self._final = None  # smoothed Trajectory given by finalize()
        self._closed = False

    def start(self) -> None:
        """Reset the clock (call right before the first frame) for the frames/s figure."""
        self._t0 = self._t_last = time.perf_counter()

    def finalize(self, trajectory) -> None:
        """Use the final smoothed ``trajectory`` for the ground-truth metrics."""
        self._final = trajectory

    def on_frame(self, result: FrameResult, gt_pose: np.ndarray | None = None) -> None:
        self.frames += 1
        self._t_last = time.perf_counter()
        self._states[result.state] += 1
        if result.skipped:
            self.skipped += 1
        else:
            tr = result.tracks
            self._tracks.append(len(tr))
            self._tracked.append(int(np.count_nonzero(~tr.is_new)))
            self._inlier_ratio.append(result.inlier_ratio)
            self._lengths.extend(result.ended.age.tolist())
            self._ended.update(result.ended.reason.tolist())
            self._alive_age = dict(zip(tr.ids.tolist(), tr.age.tolist(), strict=True))
            for k, v in result.timings_ms.items():
                self._timings.setdefault(k, []).append(float(v))
        if result.is_keyframe:
            self.keyframes += 1
        if result.pose is not None and np.isfinite(result.pose).all():
            self.poses += 1
            if gt_pose is not None and np.isfinite(gt_pose).all():
                if not self._ts or result.timestamp > self._ts[-1]:
                    self._ts.append(result.timestamp)
                    self._est.append(np.asarray(result.pose, np.float64))
                    self._gt.append(np.asarray(gt_pose, np.float64))
        if self.frames % self.every == 0:
            self.write(partial=True, with_gt=False)

    def summary(self, partial: bool = False, with_gt: bool = True) -> dict[str, Any]:
        elapsed = self._t_last - self._t0
        lengths = self._lengths + list(self._alive_age.values())
        out: dict[str, Any] = {
            "frames": self.frames,
            "poses": self.poses,
            "fps": self.frames / elapsed if elapsed > 0 else 0.0,
            "mean_tracks": float(np.mean(self._tracks)) if self._tracks else 0.0,
            "mean_tracked": float(np.mean(self._tracked)) if self._tracked else 0.0,
            "mean_track_length": float(np.mean(lengths)) if lengths else 0.0,
            "mean_inlier_ratio": float(np.mean(self._inlier_ratio)) if self._inlier_ratio else 0.0,
            "keyframes": self.keyframes,
            "skipped_frames": self.skipped,
            "partial": bool(partial),
            "elapsed_s": elapsed,
            "states": dict(self._states),
            "ended_by_reason": dict(self._ended),
            "timings_ms_mean": {k: float(np.mean(v)) for k, v in self._timings.items()},
        }
        total = self._timings.get("total")
        out["frontend_fps"] = 1e3 / float(np.mean(total)) if total else 0.0
        if with_gt and self._ts:
            ts, online, gt = np.array(self._ts), np.stack(self._est), np.stack(self._gt)
            final = self._final_poses(ts)
            if final is not None:
                out.update(compute_metrics(ts, final, gt))
                out["trajectory"] = "smoothed"
                on = compute_metrics(ts, online, gt)
                for key in ("ate_rmse", "rpe_trans", "rpe_rot_deg"):
                    out[key + "_online"] = on.get(key)
            else:
                out.update(compute_metrics(ts, online, gt))
                out["trajectory"] = "online"
        out.update(self.extra)
        return out

    def _final_poses(self, ts: np.ndarray) -> np.ndarray | None:
        """Poses of the final trajectory at ``ts`` (None unless it covers all of them)."""
        if self._final is None or len(self._final) == 0:
            return None
        index = {float(t): i for i, t in enumerate(self._final.timestamps)}
        rows = [index.get(float(t)) for t in ts]
        if any(r is None for r in rows):
            return None
        return self._final.poses[np.array(rows)]

    def write(self, partial: bool = False, with_gt: bool = True) -> dict[str, Any]:
        data = self.summary(partial=partial, with_gt=with_gt)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
        os.replace(tmp, self.path)
        return data

    def close(self, partial: bool = False) -> None:
        if self._closed:
            return
        self._closed = True
        self.write(partial=partial, with_gt=True)
