"""Keypoint repeatability of the tracker's detector (re-detection) on real homography pairs.

    python benchmarks/repeatability.py [--weights A.pt B.pt ...] [--points 512] [--json OUT]

For each folder (default: HPatches churchill and Oxford graf, 640x480 as in
``tracking.py``) and pair 1 -> k, the ``--points`` keypoints `LearnedTracker.detect` finds
in each image are mapped into the other by the true homography. Repeatability at r px:
the share of the mapped keypoints that land inside the other image and have a keypoint
there within r px (both directions pooled): whether a change to the backbone (its
reliability map scores the detections) costs re-detection.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

if __package__ in (None, ""):  # run as a file: the repository root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.tracking import DEFAULT_PAIRS, BenchmarkError, real_pairs  # noqa: E402
from tracker.learned import LearnedTracker, shipped_weights  # noqa: E402

RADII = (1.0, 3.0)


def _map(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    q = np.c_[points, np.ones(len(points))] @ H.T
    return q[:, :2] / q[:, 2:]


def _repeated(points: np.ndarray, other: np.ndarray, H: np.ndarray, shape, radius: float):
    """(mapped points inside the other image, of those with a keypoint within radius)."""
    h, w = shape
    mapped = _map(H, points)
    inside = (mapped[:, 0] >= 0) & (mapped[:, 0] <= w - 1)
    inside &= (mapped[:, 1] >= 0) & (mapped[:, 1] <= h - 1)
    mapped = mapped[inside]
    if len(mapped) == 0 or len(other) == 0:
        return int(inside.sum()), 0
    d = np.linalg.norm(mapped[:, None, :] - other[None, :, :], axis=-1).min(axis=1)
    return len(mapped), int((d <= radius).sum())


@torch.inference_mode()
def repeatability(weights: str, folders, points: int, size=(640, 480)) -> dict:
    """Per folder and over all pairs: repeatability at each radius of ``RADII``."""
    tracker = LearnedTracker(weights=weights)
    result: dict = {}
    totals = {r: [0, 0] for r in RADII}
    for folder in folders:
        sums = {r: [0, 0] for r in RADII}
        for pair in real_pairs(Path(folder), size):
            k1 = tracker.detect(tracker.prepare(pair.image1), points).points
            k2 = tracker.detect(tracker.prepare(pair.image2), points).points
            for r in RADII:
                for a, b, H, shape in (
                    (k1, k2, pair.H, pair.image2.shape),
                    (k2, k1, np.linalg.inv(pair.H), pair.image1.shape),
                ):
                    n, hit = _repeated(a, b, H, shape, r)
                    sums[r][0] += n
                    sums[r][1] += hit
        result[Path(folder).name] = {f"rep@{r:g}": s[1] / max(s[0], 1) for r, s in sums.items()}
        for r in RADII:
            totals[r][0] += sums[r][0]
            totals[r][1] += sums[r][1]
    result["all"] = {f"rep@{r:g}": s[1] / max(s[0], 1) for r, s in totals.items()}
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", nargs="+", default=[str(shipped_weights())])
    ap.add_argument("--pairs", nargs="+", type=Path, default=list(DEFAULT_PAIRS))
    ap.add_argument("--points", type=int, default=512)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    missing = [str(f) for f in args.pairs if not Path(f).is_dir()]
    if missing:
        print(f"error: no such pair folder: {', '.join(missing)}")
        return 2
    torch.set_num_threads(1)
    rows = {}
    try:
        for w in args.weights:
            rows[w] = repeatability(w, args.pairs, args.points)
    except BenchmarkError as exc:
        print(f"error: {exc}")
        return 2
    sets = list(next(iter(rows.values())))
    head = " | ".join(f"{s} rep@{r:g}" for s in sets for r in RADII)
    print(f"| weights | {head} |")
    print("|---" * (1 + len(sets) * len(RADII)) + "|")
    for w, res in rows.items():
        cells = " | ".join(f"{100 * res[s][f'rep@{r:g}']:.1f} %" for s in sets for r in RADII)
        print(f"| {w} | {cells} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"points": args.points, "results": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
