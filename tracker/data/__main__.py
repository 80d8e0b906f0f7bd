"""Preview training pairs, or write a pair cache.

    python -m tracker.data --kind primitives --out pairs.png
    python -m tracker.data cache --kind rendered --count 6000 --size 192 192 --out runs/cache/r

In the preview each row is one pair (image 1 | image 2); queries are drawn green where
visible in image 2 (with their true position there), red where occluded or outside.
Prints per-kind stats.
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np

from tracker.data import KINDS, DataError, PairConfig, make_pair_dataset


def draw_pair(sample: dict) -> np.ndarray:
    """Side-by-side BGR image of one numpy sample with its queries."""
    a = cv2.cvtColor(sample["image1"], cv2.COLOR_GRAY2BGR)
    b = cv2.cvtColor(sample["image2"], cv2.COLOR_GRAY2BGR)
    for p, q, v in zip(sample["points1"], sample["points2"], sample["visible"], strict=True):
        colour = (0, 200, 0) if v else (0, 0, 255)
        cv2.circle(a, (int(round(p[0])), int(round(p[1]))), 2, colour, -1)
        if v:
            cv2.circle(b, (int(round(q[0])), int(round(q[1]))), 2, colour, -1)
    return np.hstack([a, b])


def cache_main(argv: list[str]) -> None:
    from tracker.data.cache import write_cache

    ap = argparse.ArgumentParser(prog="python -m tracker.data cache")
    ap.add_argument("--kind", default="rendered", choices=KINDS)
    ap.add_argument("--split", default="train", choices=("train", "val"))
    ap.add_argument("--count", type=int, required=True, help="samples to cache")
    ap.add_argument("--size", type=int, nargs=2, default=(192, 192), metavar=("H", "W"))
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--max-gap", type=int, default=PairConfig.max_gap, help="rendered: frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="processes writing shards")
    ap.add_argument("--out", required=True, help="cache folder (completed if it exists)")
    args = ap.parse_args(argv)
    cfg = PairConfig(
        height=args.size[0], width=args.size[1], num_points=args.points, max_gap=args.max_gap
    )
    cfg.validate()
    t0 = time.perf_counter()
    out = write_cache(args.kind, args.split, cfg, args.seed, args.count, args.out, jobs=args.jobs)
    print(f"cache {out} complete ({time.perf_counter() - t0:.0f} s)")


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "cache":
        try:
            cache_main(argv[1:])
        except DataError as exc:
            raise SystemExit(f"error: {exc}") from None
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kind", default="homography", choices=KINDS)
    ap.add_argument("--split", default="train", choices=("train", "val"))
    ap.add_argument("--count", type=int, default=4, help="pairs to draw")
    ap.add_argument("--size", type=int, nargs=2, default=(256, 256), metavar=("H", "W"))
    ap.add_argument("--points", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-occluded", action="store_true", help="visible queries only")
    ap.add_argument("--out", default=None, help="write the preview PNG here")
    args = ap.parse_args(argv)
    cfg = PairConfig(
        height=args.size[0],
        width=args.size[1],
        num_points=args.points,
        include_occluded=not args.no_occluded,
    )
    ds = make_pair_dataset(args.kind, args.split, cfg, seed=args.seed)
    rows, hidden, motion = [], [], []
    t0 = time.perf_counter()
    for i in range(args.count):
        s = ds.sample_numpy(i)
        rows.append(draw_pair(s))
        hidden.append(1.0 - s["visible"].mean())
        v = s["visible"]
        motion.append(np.median(np.linalg.norm(s["points2"][v] - s["points1"][v], axis=1)))
    dt = (time.perf_counter() - t0) / max(args.count, 1)
    print(
        f"{args.kind}/{args.split}: {dt * 1000:.1f} ms per pair, not visible "
        f"{100 * np.mean(hidden):.1f} %, median motion of visible points {np.median(motion):.1f} px"
    )
    if args.out:
        cv2.imwrite(args.out, np.vstack(rows))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
