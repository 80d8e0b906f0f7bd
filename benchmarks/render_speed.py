"""Speed of the synthetic renderer (vo_front.synthetic) on this machine.

    python benchmarks/render_speed.py                 # 300 frames, 640x480, handheld
    python benchmarks/render_speed.py --frames 100 --profiles handheld,fast,occlusion

Prints a markdown table: scene build time; render-only frames/s (z-buffered
rasterisation, ``SyntheticScene.render_buffers``); render + photometric (exposure,
noise); a full ``render_sequence`` into a temporary folder (PNG colour + 16-bit
depth written by two threads); and ``render_pair`` at 320x256 (tracker training).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from vo_front.synthetic import (
    PROFILES,
    SyntheticConfig,
    SyntheticScene,
    camera_path,
    render_pair,
    render_sequence_stats,
)
from vo_front.synthetic.photometric import apply_photometric

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "photos" / "bsds_train"


def _row(name: str, frames: int, seconds: float, note: str = "") -> str:
    fps = frames / seconds if seconds > 0 else float("inf")
    return f"| {name} | {frames} | {seconds:.2f} | {fps:.1f} | {1000 / fps:.1f} | {note} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--profiles", default="handheld", help="comma-separated, or 'all'")
    ap.add_argument("--textures", default=None, help="photo folder for one extra row")
    args = ap.parse_args()
    profiles = list(PROFILES) if args.profiles == "all" else args.profiles.split(",")
    textures = args.textures or (str(PHOTOS) if PHOTOS.is_dir() else None)
    print(
        f"# vo_front.synthetic render speed, {args.width}x{args.height}, {args.frames} frames, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}\n"
    )
    print("| what | frames | seconds | frames/s | ms/frame | note |")
    print("|---|---|---|---|---|---|")
    for profile in profiles:
        cfg = SyntheticConfig(
            frames=args.frames, profile=profile, width=args.width, height=args.height
        )
        t0 = time.perf_counter()
        scene = SyntheticScene.from_config(cfg)
        build = time.perf_counter() - t0
        poses = camera_path(cfg).poses(np.arange(cfg.frames) / cfg.fps)
        t0 = time.perf_counter()
        bufs = [scene.render_buffers(p) for p in poses]
        render = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for b in bufs:
            apply_photometric(b.image, 1.1, cfg.noise_sigma, rng)
            _ = b.depth
        photo = time.perf_counter() - t0
        del bufs
        print(_row(f"{profile}: scene build (procedural)", 1, build, "once per sequence"))
        print(_row(f"{profile}: render only", cfg.frames, render, "z-buffer + warps"))
        print(
            _row(
                f"{profile}: render + photometric",
                cfg.frames,
                render + photo,
                "exposure, noise, depth",
            )
        )
        with tempfile.TemporaryDirectory() as tmp:
            _, stats = render_sequence_stats(Path(tmp) / "seq", cfg)
            size = sum(f.stat().st_size for f in (Path(tmp) / "seq").rglob("*.png")) / 1e6
        print(
            _row(
                f"{profile}: render_sequence to disk",
                cfg.frames,
                stats["total_s"],
                f"incl. scene build and PNG writing, {size:.0f} MB",
            )
        )
    if textures:
        cfg = SyntheticConfig(
            frames=args.frames, width=args.width, height=args.height, textures=textures
        )
        with tempfile.TemporaryDirectory() as tmp:
            _, stats = render_sequence_stats(Path(tmp) / "seq", cfg)
        print(
            _row(
                "handheld, photo textures: scene build",
                1,
                stats["scene_build_s"],
                Path(textures).name,
            )
        )
        print(
            _row(
                "handheld, photo textures: render_sequence",
                cfg.frames,
                stats["total_s"],
                "incl. scene build and PNG writing",
            )
        )
    cfg = SyntheticConfig(
        frames=min(args.frames, 60), width=args.width, height=args.height, motion_blur=4
    )
    with tempfile.TemporaryDirectory() as tmp:
        _, stats = render_sequence_stats(Path(tmp) / "seq", cfg)
    print(
        _row(
            "handheld, motion blur 4 sub-frames",
            cfg.frames,
            stats["total_s"],
            "incl. scene build and PNG writing",
        )
    )
    render_pair(0, pairs_per_scene=10**9)  # build + cache the scene
    n = 50
    t0 = time.perf_counter()
    for s in range(1, n + 1):
        render_pair(s, pairs_per_scene=10**9)
    print(
        _row(
            "render_pair 320x256 (cached scene)",
            n,
            time.perf_counter() - t0,
            "pairs, not frames: 2 renders + exact tracks ready",
        )
    )


if __name__ == "__main__":
    main()
