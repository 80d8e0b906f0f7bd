"""Sub-pixel error of the learned tracker by anchor gap, with each photometric polish.

    python experiments/subpixel.py SEQ [--anchors 0,40,...] [--gaps 1,3,6,10,15,19] [--json OUT]

``SEQ`` is a rendered sequence (``python -m synthetic``: it has depth maps). On
each anchor frame the tracker detects up to 512 points and tracks them straight into the
frames ``gap`` later, as the anchored front-end does. Its positions are scored against the
rendered truth with no polish (the model's own output), with the translation-only
Lucas-Kanade polish, and with the translation + affine polish (the default,
``RefineConfig.affine_window``). Only points the tracker keeps (TRACKED, with the
forward-backward check) and that are visible in truth count. Per gap and polish: the
median error, the mean error of the points within 2 px (the sub-pixel part) and the share
more than 2 px off (wrong matches).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

POLISHES = ("none", "translation", "affine")


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: use integers, e.g. 1,3,6") from None


def rendered_sequence(text: str) -> Path:
    """argparse type: a folder rendered by ``synthetic`` (it has depth maps)."""
    path = Path(text)
    if not (path / "depth.txt").exists():
        raise argparse.ArgumentTypeError(
            f"{path}: not a rendered sequence (no depth.txt); render one with "
            "python -m synthetic --out DIR"
        )
    return path


def measure(seq_path: Path, anchors: list[int], gaps: list[int]) -> dict:
    """{gap: {polish: errors (px) of every scored point}} and the polish times (s)."""
    from synthetic.tracks import SequenceGroundTruth
    from tracker.base import TrackStatus
    from tracker.refine import RefineConfig, refine_positions
    from tracker.registry import create_tracker
    from vo_front.sequences import open_sequence

    truth, seq = SequenceGroundTruth(seq_path), open_sequence(seq_path)
    tracker = create_tracker("transformer", photometric_refine=False, fb_check=True)
    configs = {"translation": RefineConfig(affine_window=None), "affine": RefineConfig()}
    errors = {g: {p: [] for p in POLISHES} for g in gaps}
    seconds = dict.fromkeys(configs, 0.0)
    for k0 in anchors:
        image0 = seq.read(k0).image
        feats0 = tracker.prepare(image0)
        queries = tracker.detect(feats0, 512).points.astype(np.float32)
        for gap in gaps:
            if k0 + gap >= len(truth) or len(queries) == 0:
                continue
            image1 = seq.read(k0 + gap).image
            out = tracker.track(feats0, queries, tracker.prepare(image1))
            true_pos, visible = truth.gt_tracks(queries.astype(np.float64), k0, gap)
            keep = (out.status == TrackStatus.TRACKED) & visible
            raw = out.points[keep]
            positions = {"none": raw}
            for name, config in configs.items():
                t0 = time.perf_counter()
                positions[name], _ = refine_positions(image0, queries[keep], image1, raw, config)
                seconds[name] += time.perf_counter() - t0
            for name, pos in positions.items():
                errors[gap][name].append(np.linalg.norm(pos - true_pos[keep], axis=1))
    return {"errors": errors, "seconds": seconds}


def summarise(errors: dict) -> list[dict]:
    rows = []
    for gap, by_polish in errors.items():
        for polish, chunks in by_polish.items():
            err = np.concatenate(chunks) if chunks else np.zeros(0)
            small = err[err <= 2.0]
            rows.append(
                {
                    "gap": gap,
                    "polish": polish,
                    "points": int(len(err)),
                    "median_px": float(np.median(err)) if len(err) else None,
                    "mean_within_2px": float(small.mean()) if len(small) else None,
                    "share_over_2px": float((err > 2.0).mean()) if len(err) else None,
                }
            )
    return rows


def table(rows: list[dict]) -> str:
    head = "| gap | " + " | ".join(f"{p}: median / mean <= 2 px / > 2 px" for p in POLISHES) + " |"
    lines = [head, "|---|" + "---|" * len(POLISHES)]
    for gap in dict.fromkeys(r["gap"] for r in rows):
        cells = []
        for polish in POLISHES:
            r = next(x for x in rows if x["gap"] == gap and x["polish"] == polish)
            if r["points"] == 0:
                cells.append("—")
                continue
            cells.append(
                f"{r['median_px']:.3f} / {r['mean_within_2px']:.3f} / "
                f"{100 * r['share_over_2px']:.1f} %"
            )
        lines.append(f"| {gap} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequence", type=rendered_sequence, help="rendered sequence (with depth maps)")
    p.add_argument("--anchors", type=_ints, default=list(range(0, 280, 40)), help="anchor frames")
    p.add_argument("--gaps", type=_ints, default=[1, 3, 6, 10, 15, 19], help="frames after it")
    p.add_argument("--json", type=Path, default=None, help="write the rows here")
    args = p.parse_args(argv)
    result = measure(args.sequence, args.anchors, args.gaps)
    rows = summarise(result["errors"])
    print(table(rows))
    calls = len(args.anchors) * len(args.gaps)
    times = ", ".join(f"{k} {1000 * v / calls:.1f}" for k, v in result["seconds"].items())
    print(f"\npolish ms per call ({calls} calls, up to 512 points): {times}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {"sequence": str(args.sequence), "rows": rows, "seconds": result["seconds"]}
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
