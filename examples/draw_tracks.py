"""Draw one frame of a run with its track tails into a PNG (for the README / a quick look).

    python examples/draw_tracks.py OUT_DIR [--frame K] [--tail 10] [--png docs/images/x.png]

OUT_DIR is a ``vo-front`` output folder (its ``tracks.csv`` and ``metrics.json``, which
names the sequence). Tails are the last ``--tail`` positions of every track alive in
frame K: green = tracked, blue dot = new in frame K, colour of a tail from yellow (young)
to green (old).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np


def load_tracks(path: Path, first: int, last: int) -> dict[int, list[tuple[int, float, float]]]:
    """id -> [(frame, u, v), ...] for frames first..last of ``tracks.csv``."""
    tracks: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            k = int(row["frame"])
            if first <= k <= last:
                tracks[int(row["id"])].append((k, float(row["u"]), float(row["v"])))
    return tracks


def draw(image: np.ndarray, tracks: dict, frame: int, max_width: int = 640) -> np.ndarray:
    """Colour image with tails of the tracks alive in ``frame``."""
    img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    scale = min(1.0, max_width / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    img = img.copy()
    s = 4  # fixed-point shift for sub-pixel drawing
    for obs in tracks.values():
        if obs[-1][0] != frame:
            continue
        pts = np.array([[u, v] for _, u, v in obs]) * scale
        age = min(len(pts) / 10.0, 1.0)
        colour = (0, 255, int(255 * (1 - age)))  # BGR: yellow (young) -> green (old)
        ip = np.round(pts * (1 << s)).astype(np.int32)
        if len(ip) >= 2:
            cv2.polylines(img, [ip.reshape(-1, 1, 2)], False, colour, 1, cv2.LINE_AA, shift=s)
            cv2.circle(img, tuple(ip[-1]), 2 << s, (0, 200, 0), -1, cv2.LINE_AA, shift=s)
        else:
            cv2.circle(img, tuple(ip[-1]), 2 << s, (255, 150, 40), -1, cv2.LINE_AA, shift=s)
    return img


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Draw track tails of one frame of a vo-front run.")
    p.add_argument("out_dir", type=Path, help="a vo-front output folder")
    p.add_argument("--frame", type=int, default=None, help="frame index (default: the middle)")
    p.add_argument("--tail", type=int, default=10, help="positions per tail")
    p.add_argument("--sequence", type=Path, default=None, help="override the sequence path")
    p.add_argument("--png", type=Path, default=None, help="output PNG (default OUT_DIR/tracks.png)")
    p.add_argument("--max-width", type=int, default=640)
    args = p.parse_args(argv)

    from vo_front.errors import VoFrontError
    from vo_front.sequences import open_sequence

    csv_path, metrics_path = args.out_dir / "tracks.csv", args.out_dir / "metrics.json"
    if not csv_path.exists():
        print(
            f"draw_tracks: error: {csv_path} not found; pass a vo-front --out folder",
            file=sys.stderr,
        )
        return 2
    seq_path = args.sequence
    if seq_path is None:
        try:
            seq_path = Path(json.loads(metrics_path.read_text())["sequence"])
        except (OSError, KeyError, ValueError):
            print(
                f"draw_tracks: error: {metrics_path} names no sequence; pass --sequence",
                file=sys.stderr,
            )
            return 2
    try:
        seq = open_sequence(seq_path)
        frames = json.loads(metrics_path.read_text()).get("frames", len(seq))
        k = frames // 2 if args.frame is None else args.frame
        image = seq.read(k, color=True).image
    except (VoFrontError, IndexError) as exc:
        print(f"draw_tracks: error: {exc}", file=sys.stderr)
        return 2
    tracks = load_tracks(csv_path, k - args.tail + 1, k)
    out = draw(image, tracks, k, args.max_width)
    png = args.png or args.out_dir / "tracks.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(png), out, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {png} (frame {k}, {sum(o[-1][0] == k for o in tracks.values())} tracks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
