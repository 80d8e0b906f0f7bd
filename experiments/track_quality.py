"""The front-end's tracks against rendered truth: why they end, and how far off they are.

    python experiments/track_quality.py SEQ [--trackers transformer,klt] [--frames 150]
                                            [--every 3] [--set KEY=VALUE ...] [--json OUT]

``SEQ`` is a rendered sequence (``python -m synthetic``: it has depth maps). Each
tracker runs through the full front-end (odometry included, so geometric outliers end
tracks as they do in a run). Every track's first position is carried through the rendered
depth and poses, which gives its true position in every later frame and whether it is
visible there (``--set``: front-end settings, e.g. ``frontend.border_band=null``). Two
tables per tracker:

- why tracks end: count, median age, the share truly visible where they ended, of those the
  share within 16 px of the image edge, and their median error (a visible track that the
  tracker or the geometry ended although it was right is a track cut short);
- the live tracks' error (every ``--every``-th frame) by their true distance to the image
  edge: count, median, share more than 1 and 2 px off.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a file: the repo root holds the experiments package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.subpixel import rendered_sequence  # noqa: E402

EDGE_BINS = ((0, 4), (4, 8), (8, 12), (12, 16), (16, 32), (32, None))
NEAR_EDGE_PX = 16


def _truth_by_birth(truth, births: dict, ids: np.ndarray, frame: int):
    """True positions (N, 2) in ``frame`` and visibility of the tracks ``ids``, each carried
    from its first position (one ground-truth call per birth frame)."""
    pos = np.full((len(ids), 2), np.nan)
    visible = np.zeros(len(ids), bool)
    groups = defaultdict(list)
    for row, tid in enumerate(ids.tolist()):
        groups[births[tid][0]].append(row)
    for t0, rows in groups.items():
        p0 = np.array([births[int(ids[r])][1] for r in rows], np.float64)
        if t0 == frame:
            pos[rows], visible[rows] = p0, True
        else:
            pos[rows], visible[rows] = truth.gt_tracks(p0, t0, frame - t0)
    return pos, visible


def measure(seq_path: Path, tracker: str, frames: int, every: int, overrides=()) -> dict:
    """Per end reason: (age, visible, edge distance, error) rows; live: (error, edge distance).
    ``overrides``: `VOConfig.override` assignments applied after the tracker's name."""
    from synthetic.tracks import SequenceGroundTruth
    from tracker.base import edge_distance
    from vo_front.config import VOConfig
    from vo_front.frontend import Frontend
    from vo_front.sequences import open_sequence

    seq, truth = open_sequence(seq_path), SequenceGroundTruth(seq_path)
    cam = seq.camera
    shape = (cam.height, cam.width)
    frontend = Frontend(cam, VOConfig().override([f"tracker.name={tracker}", *overrides]))
    births: dict[int, tuple[int, np.ndarray]] = {}
    ends: dict[str, list] = defaultdict(list)
    live = []
    for i in range(min(frames, len(seq), len(truth))):
        frame = seq.read(i)
        result = frontend.process(frame.image, frame.timestamp)
        ended = result.ended
        known = np.array([int(t) in births for t in ended.ids], bool)
        if known.any():
            true, vis = _truth_by_birth(truth, births, ended.ids[known], i)
            err = np.linalg.norm(ended.pixels[known] - true, axis=1)
            edge = edge_distance(true, shape)
            for row in zip(ended.reason[known], ended.age[known], vis, edge, err, strict=True):
                ends[str(row[0])].append(row[1:])
        tracks = result.tracks
        for tid, px in zip(tracks.ids[tracks.is_new], tracks.pixels[tracks.is_new], strict=True):
            births[int(tid)] = (i, px.astype(np.float64))
        if i % every == every - 1:
            old = ~tracks.is_new
            true, vis = _truth_by_birth(truth, births, tracks.ids[old], i)
            err = np.linalg.norm(tracks.pixels[old] - true, axis=1)[vis]
            live.append(np.stack([err, edge_distance(true[vis], shape)], 1))
    live_rows = np.concatenate(live) if live else np.zeros((0, 2))
    return {"ends": {k: np.array(v, float) for k, v in ends.items()}, "live": live_rows}


def summarise(measured: dict) -> dict:
    ends = {}
    for reason, rows in sorted(measured["ends"].items(), key=lambda kv: -len(kv[1])):
        age, vis, edge, err = rows.T
        seen = vis > 0
        ends[reason] = {
            "count": len(rows),
            "median_age": float(np.median(age)),
            "share_visible": float(seen.mean()),
            "share_near_edge_of_visible": float((edge[seen] < NEAR_EDGE_PX).mean())
            if seen.any()
            else None,
            "median_error_px_of_visible": float(np.median(err[seen])) if seen.any() else None,
        }
    live, by_edge = measured["live"], []
    for lo, hi in EDGE_BINS:
        m = (live[:, 1] >= lo) & (live[:, 1] < (np.inf if hi is None else hi))
        err = live[m, 0]
        by_edge.append(
            {
                "edge_px": [lo, hi],
                "points": int(m.sum()),
                "median_px": float(np.median(err)) if len(err) else None,
                "share_over_1px": float((err > 1).mean()) if len(err) else None,
                "share_over_2px": float((err > 2).mean()) if len(err) else None,
            }
        )
    return {"ends": ends, "live_by_edge_distance": by_edge}


def _pct(v) -> str:
    return "—" if v is None else f"{100 * v:.1f} %"


def _px(v) -> str:
    return "—" if v is None else f"{v:.2f}"


def table(name: str, summary: dict) -> str:
    lines = [
        f"{name}: why tracks end",
        "",
        "| reason | count | median age | truly visible | of those near the edge | "
        "their median error (px) |",
        "|---|---|---|---|---|---|",
    ]
    for reason, r in summary["ends"].items():
        lines.append(
            f"| {reason} | {r['count']} | {r['median_age']:.0f} | {_pct(r['share_visible'])} | "
            f"{_pct(r['share_near_edge_of_visible'])} | {_px(r['median_error_px_of_visible'])} |"
        )
    lines += [
        "",
        f"{name}: live tracks' error by their distance to the image edge",
        "",
        "| edge (px) | points | median (px) | > 1 px | > 2 px |",
        "|---|---|---|---|---|",
    ]
    for r in summary["live_by_edge_distance"]:
        lo, hi = r["edge_px"]
        span = f"{lo}+" if hi is None else f"{lo}-{hi}"
        lines.append(
            f"| {span} | {r['points']} | {_px(r['median_px'])} | {_pct(r['share_over_1px'])} | "
            f"{_pct(r['share_over_2px'])} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from vo_front.config import VOConfig
    from vo_front.errors import VoFrontError

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequence", type=rendered_sequence, help="rendered sequence (with depth maps)")
    p.add_argument("--trackers", default="transformer,klt", help="comma-separated")
    p.add_argument("--frames", type=int, default=150, help="frames to run (from the first)")
    p.add_argument("--every", type=int, default=3, help="score the live tracks every N frames")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a VOConfig setting, e.g. frontend.border_band=null (repeatable)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the summaries here")
    args = p.parse_args(argv)
    if args.frames < 2 or args.every < 1:
        p.error("--frames must be >= 2 and --every >= 1")
    try:
        VOConfig().override(args.overrides)  # a bad key fails here, before any run
    except VoFrontError as exc:
        p.error(str(exc))
    doc = {"sequence": str(args.sequence), "frames": args.frames, "set": args.overrides}
    for name in [t.strip() for t in args.trackers.split(",") if t.strip()]:
        summary = summarise(measure(args.sequence, name, args.frames, args.every, args.overrides))
        doc[name] = summary
        print(table(name, summary) + "\n")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
