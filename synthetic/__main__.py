"""``python -m synthetic --out DIR``: render one synthetic sequence."""

from __future__ import annotations

import argparse
import sys

from synthetic.config import PROFILES, SyntheticConfig
from synthetic.errors import SyntheticError
from synthetic.sequence import render_sequence_stats


def build_parser() -> argparse.ArgumentParser:
    d = SyntheticConfig()
    profiles = "\n".join(
        f"  {name:<13} {h} (speed {s:g} m/s, look-around {r:g} deg/s)"
        for name, (s, r, _, h) in PROFILES.items()
    )
    p = argparse.ArgumentParser(
        prog="python -m synthetic",
        description="Render a textured-room sequence with exact ground truth (TUM layout: "
        "rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt, camera.yaml).",
        epilog="profiles:\n" + profiles,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="output folder (new, empty, or an earlier render)")
    p.add_argument("--frames", type=int, default=d.frames, help=f"frames (default {d.frames})")
    p.add_argument(
        "--profile",
        default=d.profile,
        choices=sorted(PROFILES),
        help=f"motion profile (default {d.profile})",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="scene/trajectory/noise seed")
    p.add_argument(
        "--textures",
        default=None,
        help="folder of photos for the textures (default: procedural textures)",
    )
    p.add_argument("--width", type=int, default=d.width)
    p.add_argument("--height", type=int, default=d.height)
    p.add_argument("--fps", type=float, default=d.fps, help="frame rate, Hz (timestamps)")
    p.add_argument("--speed", type=float, default=None, help="m/s (default: the profile's)")
    p.add_argument(
        "--rotation-rate",
        type=float,
        default=None,
        help="RMS look-around rate, deg/s (default: the profile's)",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=d.noise_sigma,
        help=f"sensor noise sigma, grey levels (default {d.noise_sigma:g})",
    )
    p.add_argument(
        "--exposure",
        type=float,
        default=None,
        help="log-exposure variation amplitude (default: the profile's)",
    )
    p.add_argument(
        "--motion-blur",
        type=int,
        default=d.motion_blur,
        help="sub-frames averaged per frame, 0 = off",
    )
    p.add_argument(
        "--texel-size",
        type=float,
        default=d.texel_size,
        help=f"texture resolution, metres per texel (default {d.texel_size:g})",
    )
    p.add_argument(
        "--antialias",
        type=int,
        default=d.antialias,
        help="supersampling factor 1-4 for anti-aliased edges (default 1 = off)",
    )
    p.add_argument("--no-depth", action="store_true", help="do not write depth maps")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = SyntheticConfig(
        frames=args.frames,
        profile=args.profile,
        seed=args.seed,
        width=args.width,
        height=args.height,
        fps=args.fps,
        speed=args.speed,
        rotation_rate=args.rotation_rate,
        textures=args.textures,
        noise_sigma=args.noise,
        exposure_variation=args.exposure,
        motion_blur=args.motion_blur,
        texel_size=args.texel_size,
        antialias=args.antialias,
        write_depth=not args.no_depth,
    )
    try:
        out, s = render_sequence_stats(args.out, config, progress=True)
    except SyntheticError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(
        f"wrote {s['frames']} frames ({config.width}x{config.height}, {config.profile}, "
        f"seed {config.seed}) to {out}\n"
        f"path length {s['path_length_m']:.2f} m, mean speed {s['mean_speed_mps']:.2f} m/s, "
        f"mean rotation {s['mean_rotation_dps']:.1f} deg/s\n"
        f"time {s['total_s']:.1f} s (scene {s['scene_build_s']:.1f} s, "
        f"{s['fps_total']:.1f} frames/s overall)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
