"""Speed of the synthetic renderer (`synthetic`) on this machine.

    python experiments/render_speed.py                 # 300 frames, 640x480, handheld
    python experiments/render_speed.py --frames 100 --profiles handheld,fast,occlusion
    python experiments/render_speed.py --gt-check      # + KLT vs ground-truth tracks

Prints a markdown table: scene build time; render-only frames/s (z-buffered
rasterisation, ``SyntheticScene.render_buffers``); render + photometric (exposure,
noise); a full ``render_sequence`` into a temporary folder (PNG colour + 16-bit
depth written by two threads); and ``render_pair`` at 320x256 (tracker training).
Wall time depends on what else runs on the machine, so the process CPU time per
frame (all threads) is printed too, and the load average at the start.
With ``--gt-check`` it also tracks Shi-Tomasi corners with OpenCV's pyramidal LK
between consecutive frames and reports the distance to the ground-truth tracks
(an end-to-end check that images, poses and depth maps agree).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from synthetic import (
    PROFILES,
    SequenceGroundTruth,
    SyntheticConfig,
    SyntheticScene,
    camera_path,
    render_pair,
    render_sequence_stats,
)
from synthetic.photometric import apply_photometric

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "photos" / "bsds_train"


class Clock:
    """Wall and process CPU time (all threads) of a block."""

    def __enter__(self) -> Clock:
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.t0
        self.cpu = time.process_time() - self.c0


def row(name: str, n: int, wall: float, cpu: float, note: str = "") -> str:
    fps = n / wall if wall > 0 else float("inf")
    return (
        f"| {name} | {n} | {wall:.2f} | {fps:.1f} | {1000 * wall / n:.1f} | "
        f"{1000 * cpu / n:.1f} | {note} |"
    )


def speed(frames: int, width: int, height: int, profiles: list[str], textures: str | None):
    print(
        f"# synthetic render speed, {width}x{height}, {frames} frames, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the start\n"
    )
    print("| what | frames | seconds | frames/s | ms/frame | CPU ms/frame | note |")
    print("|---|---|---|---|---|---|---|")
    for profile in profiles:
        cfg = SyntheticConfig(frames=frames, profile=profile, width=width, height=height)
        with Clock() as build:
            scene = SyntheticScene.from_config(cfg)
        poses = camera_path(cfg).poses(np.arange(cfg.frames) / cfg.fps)
        with Clock() as render:
            bufs = [scene.render_buffers(p) for p in poses]
        rng = np.random.default_rng(0)
        with Clock() as photo:
            for b in bufs:
                apply_photometric(b.image, 1.1, cfg.noise_sigma, rng)
                _ = b.depth
        del bufs
        print(row(f"{profile}: scene build", 1, build.wall, build.cpu, "procedural textures"))
        print(row(f"{profile}: render only", frames, render.wall, render.cpu, "z-buffer + warps"))
        print(
            row(
                f"{profile}: render + photometric",
                frames,
                render.wall + photo.wall,
                render.cpu + photo.cpu,
                "+ exposure, noise, depth",
            )
        )
        with tempfile.TemporaryDirectory() as tmp, Clock() as seq:
            render_sequence_stats(Path(tmp) / "seq", cfg)
            size = sum(f.stat().st_size for f in (Path(tmp) / "seq").rglob("*.png")) / 1e6
        note = f"scene build + PNG writing included, {size:.0f} MB"
        print(row(f"{profile}: render_sequence to disk", frames, seq.wall, seq.cpu, note))
    if textures:
        cfg = SyntheticConfig(frames=frames, width=width, height=height, textures=textures)
        with tempfile.TemporaryDirectory() as tmp, Clock() as seq:
            render_sequence_stats(Path(tmp) / "seq", cfg)
        note = f"{Path(textures).name} photos, scene build + PNG writing included"
        print(row("handheld, photos: render_sequence", frames, seq.wall, seq.cpu, note))
    cfg = SyntheticConfig(frames=min(frames, 60), width=width, height=height, motion_blur=4)
    with tempfile.TemporaryDirectory() as tmp, Clock() as seq:
        render_sequence_stats(Path(tmp) / "seq", cfg)
    print(
        row(
            "handheld, motion blur 4: render_sequence",
            cfg.frames,
            seq.wall,
            seq.cpu,
            "4 renders per frame",
        )
    )
    render_pair(0, pairs_per_scene=10**9)  # build + cache the scene
    n = 50
    with Clock() as pairs:
        for s in range(1, n + 1):
            render_pair(s, pairs_per_scene=10**9)
    print(
        row("render_pair 320x256 (cached scene)", n, pairs.wall, pairs.cpu, "per pair (2 renders)")
    )


def gt_check(width: int, height: int, textures: str | None) -> None:
    """KLT (21x21, 4 levels) on frame pairs t -> t+1 vs the GT tracks, per profile."""
    print("\n| profile | tracked points | median error px | 90 % px | within 1 px | not visible |")
    print("|---|---|---|---|---|---|")
    runs = [(p, None) for p in ("handheld", "fast", "forward", "occlusion", "illumination")]
    if textures:
        runs.append(("handheld", textures))
    for profile, tex in runs:
        cfg = SyntheticConfig(frames=31, profile=profile, width=width, height=height, textures=tex)
        with tempfile.TemporaryDirectory() as tmp:
            root, _ = render_sequence_stats(Path(tmp) / "seq", cfg)
            gt = SequenceGroundTruth(root)
            frames = sorted((root / "rgb").glob("*.png"))
            errs, hidden = [], 0
            for t in range(0, 30, 3):
                a = cv2.imread(str(frames[t]), cv2.IMREAD_GRAYSCALE)
                b = cv2.imread(str(frames[t + 1]), cv2.IMREAD_GRAYSCALE)
                p = cv2.goodFeaturesToTrack(a, 500, 0.01, 8).reshape(-1, 2)
                q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(21, 21), maxLevel=3)
                g, vis = gt.gt_tracks(p, t, 1)
                ok = (st.ravel() == 1) & vis
                errs.append(np.linalg.norm(q[ok] - g[ok], axis=1))
                hidden += int((~vis).sum())
        e = np.concatenate(errs)
        name = profile + (" (photos)" if tex else "")
        print(
            f"| {name} | {len(e)} | {np.median(e):.3f} | {np.quantile(e, 0.9):.3f} | "
            f"{(e < 1).mean():.3f} | {hidden} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--profiles", default="handheld", help="comma-separated, or 'all'")
    ap.add_argument("--textures", default=None, help="photo folder (default: shared BSDS)")
    ap.add_argument("--gt-check", action="store_true", help="KLT vs GT tracks table")
    args = ap.parse_args()
    profiles = list(PROFILES) if args.profiles == "all" else args.profiles.split(",")
    textures = args.textures or (str(PHOTOS) if PHOTOS.is_dir() else None)
    speed(args.frames, args.width, args.height, profiles, textures)
    if args.gt_check:
        gt_check(args.width, args.height, textures)


if __name__ == "__main__":
    main()
