"""The run's figures, an observer of `FrameResult` like the file writers (`vo_front.outputs`).

- ``trajectory.png``: a top view of the estimate, Sim(3)-aligned onto the ground truth
  where there is one, drawn in the plane the ground truth moves in most;
- ``errors.png``: the position error (ATE) over time, and the live tracks per frame with
  the tracks that ended in it by reason.

Figures are drawn once, on ``close``, so a partial run gets them too. A figure that cannot
be drawn (one pose, no ground truth for the error curve) is left out and ``notes`` says why.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import numpy as np

from geometry.metrics import align_trajectory
from geometry.trajectory import Trajectory
from vo_front.frontend import FrameResult
from vo_front.tracks import EndReason

__all__ = ["PlotWriter", "plane_axes"]

# one colour per end reason, the same hues as the rerun recording's
REASON_COLOURS = {
    EndReason.OCCLUDED: "#e6a700",
    EndReason.LOW_CONFIDENCE: "#9467bd",
    EndReason.FB_FAILED: "#8c564b",
    EndReason.INVALID: "#7f7f7f",
    EndReason.LEFT_IMAGE: "#1f77b4",
    EndReason.OUTLIER: "#d62728",
    EndReason.RESET: "#000000",
}


def plane_axes(positions: np.ndarray) -> np.ndarray:
    """(2, 3) unit axes of the plane the ``positions`` (N, 3) spread over most: a top view
    for any world frame (z up, y down, or a camera's)."""
    centred = positions - positions.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return vt[:2]


class PlotWriter:
    """Collects poses, ground truth and track counts; draws the figures on `close`."""

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.out = Path(out)
        self.notes: list[str] = []  # one line per figure left out
        self._stamps: list[float] = []
        self._est: list[np.ndarray] = []
        self._gt: list[np.ndarray | None] = []
        self._tracks: list[int] = []
        self._ended: list[Counter] = []
        self._final: Trajectory | None = None
        self._closed = False

    def on_frame(self, result: FrameResult, gt_pose: np.ndarray | None = None) -> None:
        if result.skipped:
            return
        self._tracks.append(len(result.tracks))
        self._ended.append(Counter(result.ended.reason.tolist()))
        if result.pose is None or not np.isfinite(result.pose).all():
            return
        if self._stamps and not result.timestamp > self._stamps[-1]:
            return
        self._stamps.append(float(result.timestamp))
        self._est.append(np.asarray(result.pose, np.float64))
        ok = gt_pose is not None and np.isfinite(gt_pose).all()
        self._gt.append(np.asarray(gt_pose, np.float64) if ok else None)

    def finalize(self, trajectory: Trajectory) -> None:
        """Draw the final smoothed ``trajectory`` instead of the online poses."""
        self._final = trajectory

    def close(self, partial: bool = False) -> None:
        if self._closed:
            return
        self._closed = True
        import matplotlib

        matplotlib.use("Agg")  # files only, no display
        est, ref = self._trajectories()
        self._draw("trajectory.png", self._plot_trajectory, est, ref)
        self._draw("errors.png", self._plot_errors, est, ref)

    # ------------------------------------------------------------------ data
    def _trajectories(self) -> tuple[Trajectory | None, Trajectory | None]:
        """The estimate (smoothed where it covers every posed frame) and the ground truth
        of the frames that have it, aligned: pose i of one is pose i of the other."""
        if not self._stamps:
            return None, None
        stamps, poses = np.array(self._stamps), np.stack(self._est)
        if self._final is not None and len(self._final):
            index = {float(t): i for i, t in enumerate(self._final.timestamps)}
            rows = [index.get(t) for t in self._stamps]
            if all(r is not None for r in rows):
                poses = self._final.poses[np.array(rows)]
        with_gt = np.array([g is not None for g in self._gt])
        est = Trajectory(stamps, poses)
        if with_gt.sum() < 3:
            return est, None
        gt = np.stack([g for g in self._gt if g is not None])
        return est[np.flatnonzero(with_gt)], Trajectory(stamps[with_gt], gt)

    def _draw(self, name: str, plot, est: Trajectory | None, ref: Trajectory | None) -> None:
        import matplotlib.pyplot as plt

        fig = plot(plt, est, ref)
        if fig is None:
            return
        try:
            fig.savefig(self.out / name, dpi=110)
        except OSError as exc:
            self.notes.append(f"{name} not written ({exc.strerror or exc})")
        finally:
            plt.close(fig)

    # ------------------------------------------------------------------ figures
    def _plot_trajectory(self, plt, est: Trajectory | None, ref: Trajectory | None):
        if est is None or len(est) < 2:
            self.notes.append("trajectory.png left out: fewer than two posed frames")
            return None
        fig, ax = plt.subplots(figsize=(6.5, 6))
        aligned, why = _aligned(est, ref)
        if aligned is None:
            p = est.positions @ plane_axes(est.positions).T
            ax.plot(p[:, 0], p[:, 1], color="#d62728", lw=1.5, label="estimate")
            ax.set_title(f"top view of the estimate ({why})")
        else:
            axes = plane_axes(ref.positions)
            g, p = ref.positions @ axes.T, aligned.positions @ axes.T
            ax.plot(g[:, 0], g[:, 1], color="#2ca02c", lw=2.5, label="ground truth")
            ax.plot(p[:, 0], p[:, 1], color="#d62728", lw=1.5, label="estimate, Sim(3)-aligned")
            rmse = float(np.sqrt(np.mean(np.sum((aligned.positions - ref.positions) ** 2, 1))))
            ax.set_title(f"top view, ATE {rmse:.4g} (ground-truth units)")
        ax.plot(p[0, 0], p[0, 1], "ko", ms=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return fig

    def _plot_errors(self, plt, est: Trajectory | None, ref: Trajectory | None):
        if len(self._tracks) < 2:
            self.notes.append("errors.png left out: fewer than two processed frames")
            return None
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6))
        aligned, why = _aligned(est, ref)
        if aligned is None:
            self.notes.append(f"errors.png: no error curve ({why})")
            top.text(0.5, 0.5, why, ha="center", va="center")
            top.set_axis_off()
        else:
            errors = np.linalg.norm(aligned.positions - ref.positions, axis=1)
            rmse = float(np.sqrt(np.mean(errors**2)))
            top.plot(ref.timestamps - ref.timestamps[0], errors, color="#d62728")
            top.set_title(f"position error after Sim(3) alignment (RMSE {rmse:.4g})")
            top.set_xlabel("time (s)")
        frames = np.arange(len(self._tracks))
        bottom.plot(frames, self._tracks, color="black", lw=1.5, label="live tracks")
        base = np.zeros(len(frames))
        for reason in EndReason.ALL:
            counts = np.array([c.get(reason, 0) for c in self._ended], float)
            if counts.any():
                colour, label = REASON_COLOURS[reason], f"ended: {reason}"
                bottom.bar(frames, counts, bottom=base, width=1.0, color=colour, label=label)
                base += counts
        bottom.set_xlabel("frame")
        bottom.set_ylabel("tracks")
        bottom.legend(loc="center right", fontsize=7, ncol=2, framealpha=0.85)
        fig.tight_layout()
        return fig


def _aligned(est: Trajectory | None, ref: Trajectory | None) -> tuple[Trajectory | None, str]:
    """``est`` Sim(3)-aligned onto ``ref``, or None and why it cannot be."""
    if est is None or ref is None:
        return None, "no ground truth to compare with"
    try:
        return align_trajectory(est, ref, "sim3"), ""
    except (ValueError, np.linalg.LinAlgError):
        return None, "the estimate does not move enough to align it with the ground truth"
