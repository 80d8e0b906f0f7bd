"""Speed of the synthetic renderer (vo_front.synthetic) on this machine.

    python benchmarks/render_speed.py                 # 300 frames, 640x480, handheld
    python benchmarks/render_speed.py --frames 100 --profiles handheld,fast,occlusion

Prints a markdown table: scene build time; render-only frames/s (z-buffered
rasterisation, ``SyntheticScene.render_buffers``); render + photometric (exposure,
noise); a full ``render_sequence`` into a temporary folder (PNG colour + 16-bit
depth written by two threads); and ``render_pair`` at 320x256 (tracker training).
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
    ap.add_argument("--gt-check", action="store_true", help="KLT vs GT tracks table")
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
    if args.gt_check:
        gt_check(args.width, args.height, textures)


def gt_check(width: int, height: int, textures: str | None) -> None:
    """KLT (21x21, 4 levels) on frame pairs t -> t+1 vs the GT tracks, per profile."""
    import cv2

    from vo_front.synthetic import SequenceGroundTruth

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


if __name__ == "__main__":
    main()
