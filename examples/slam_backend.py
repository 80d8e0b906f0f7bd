"""vo_front inside another program: a small SLAM back-end fed by `FrameResult`.

    python examples/slam_backend.py [SEQ] [--tracker transformer|klt] [--max-frames N]
                                    [--out DIR]

The front-end runs frame by frame; `KeyframeMap` keeps what a mapping back-end needs from
each result (the keyframes, their undistorted observations by track id, the landmarks)
and, at the end, writes the keyframe map as a COLMAP text model (``cameras.txt``,
``images.txt``, ``points3D.txt``) that COLMAP and pycolmap read back. Without SEQ it runs
on a short rendered sequence. The per-frame contract is in docs/ARCHITECTURE.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from geometry.so3 import matrix_to_quat, se3_inverse
from geometry.trajectory import Trajectory
from vo_front import FrameResult, Frontend, VOConfig, open_sequence


class KeyframeMap:
    """The keyframes, their observations and the landmarks of a front-end run."""

    def __init__(self) -> None:
        self.keyframes: list[tuple[float, np.ndarray, np.ndarray]] = []  # t, ids, normalised
        self.landmarks: dict[int, np.ndarray] = {}  # track id -> latest world point

    def add(self, result: FrameResult) -> None:
        """Take one frame's result (call it for every frame, in order)."""
        if result.skipped:
            return
        for i, point in zip(result.landmark_ids.tolist(), result.landmarks, strict=True):
            self.landmarks[i] = point
        if result.is_keyframe:
            tracks = result.tracks
            self.keyframes.append((result.timestamp, tracks.ids, tracks.normalized))

    def write_colmap(self, folder: Path, camera, trajectory: Trajectory) -> int:
        """Write the map as a COLMAP text model with one PINHOLE camera (the observations
        are undistorted); the keyframe poses come from the front-end's final (smoothed)
        ``trajectory``. Returns the number of points written (seen by two keyframes or more)."""
        folder.mkdir(parents=True, exist_ok=True)
        pose_at = dict(zip(trajectory.timestamps.tolist(), trajectory.poses, strict=True))
        # COLMAP puts the first pixel's centre at (0.5, 0.5), OpenCV and vo_front at (0, 0)
        k = np.array([camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5])
        images, seen = [], {}  # seen: track id -> [(image id, point2D index)]
        for image_id, (t, ids, normalized) in enumerate(self.keyframes, start=1):
            if t not in pose_at:
                continue
            uv = normalized * k[:2] + k[2:]  # undistorted pixels
            images.append((image_id, se3_inverse(pose_at[t]), uv, ids))  # camera_T_world
            for index, i in enumerate(ids.tolist()):
                seen.setdefault(i, []).append((image_id, index))
        points = {i: obs for i, obs in seen.items() if i in self.landmarks and len(obs) >= 2}
        lines = [
            "# CAMERA_ID MODEL WIDTH HEIGHT fx fy cx cy",
            f"1 PINHOLE {camera.width} {camera.height} {_nums(k)}",
        ]
        (folder / "cameras.txt").write_text("\n".join(lines) + "\n")
        lines = [
            "# IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME",
            "# POINTS2D[] as (X Y POINT3D_ID)",
        ]
        for image_id, cam_T_world, uv, ids in images:
            x, y, z, w = matrix_to_quat(cam_T_world[:3, :3])
            lines.append(
                f"{image_id} {_nums([w, x, y, z, *cam_T_world[:3, 3]])} 1 kf{image_id:05d}"
            )
            point_ids = [i if i in points else -1 for i in ids.tolist()]
            lines.append(" ".join(f"{_nums(p)} {i}" for p, i in zip(uv, point_ids, strict=True)))
        (folder / "images.txt").write_text("\n".join(lines) + "\n")
        lines = ["# POINT3D_ID X Y Z R G B ERROR TRACK[] as (IMAGE_ID POINT2D_IDX)"]
        for i, obs in points.items():
            track = " ".join(f"{image} {index}" for image, index in obs)
            lines.append(f"{i} {_nums(self.landmarks[i])} 200 200 200 -1 {track}")
        (folder / "points3D.txt").write_text("\n".join(lines) + "\n")
        return len(points)


def _nums(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequence", nargs="?", type=Path, help="sequence folder (default: rendered)")
    p.add_argument("--tracker", choices=("transformer", "klt"), default="transformer")
    p.add_argument("--max-frames", type=int, default=None, metavar="N")
    p.add_argument("--out", type=Path, default=Path("out/colmap"), metavar="DIR")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.sequence
        if path is None:
            from synthetic import SyntheticConfig, render_sequence

            config = SyntheticConfig(frames=40, width=320, height=240, profile="handheld")
            path = render_sequence(Path(tmp) / "sequence", config)
        seq = open_sequence(path)
        frontend = Frontend(seq.camera, VOConfig().override([f"tracker.name={args.tracker}"]))
        backend = KeyframeMap()
        n = len(seq) if args.max_frames is None else min(len(seq), args.max_frames)
        for i in range(n):
            frame = seq[i]
            backend.add(frontend.process(frame.image, frame.timestamp))
        points = backend.write_colmap(args.out, seq.camera, frontend.trajectory())
        seq.close()
    print(f"{len(backend.keyframes)} keyframes, {points} points: COLMAP model in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
