"""Where a monocular run loses its scale: landmark depth against the rendered depth maps.

    python experiments/scale_drift.py SEQ [--tracker transformer|klt|truth] [--noise PX [--drift]]
                                         [--correct all|wrong|small] [--every 10] [--json OUT]

``SEQ`` is a rendered sequence (``python -m synthetic``: it has depth maps). For
every frame, each landmark the front-end has for a live track gets a depth ratio: its
depth in the estimated camera over the true depth at the track's pixel. Their median is
the map's scale at that frame (constant for a run without scale drift). A landmark is
*new* in the first frame it appears; the median ratio of the new landmarks over that of
the older ones in the same frame says whether new landmarks are born at the map's scale
(1.0) or nearer (< 1, the scale shrinks) or farther. The table prints, per ``--every``
frames, the scale, its change since the previous row, and the new-vs-old ratio.

``--tracker truth`` runs the odometry on the rendered ground-truth tracks
(:class:`tracker.truth.TruthTracker`), exact or with ``--noise`` px of
Gaussian noise per axis (``--drift``: added to every frame-to-frame step, a random walk): the
odometry's own share of the drift. ``--correct`` keeps a real tracker's tracks (which live,
end, are born) and replaces its positions by the truth: all of them, only its wrong
matches (> 2 px off) or only its small errors
(:class:`tracker.truth.CorrectedTracker`). The last line gives the ATE
of the run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def depth_ratios(result, depth: np.ndarray) -> dict[int, float]:
    """Landmark id -> estimated / true depth for the landmarks of ``result``'s live tracks."""
    if result.pose is None or not len(result.landmark_ids):
        return {}
    where = {int(i): k for k, i in enumerate(result.landmark_ids)}
    camera_T_world = np.linalg.inv(result.pose)
    h, w = depth.shape
    out = {}
    for tid, (u, v) in zip(result.tracks.ids, result.tracks.pixels, strict=True):
        k = where.get(int(tid))
        if k is None:
            continue
        z = camera_T_world[2, :3] @ result.landmarks[k] + camera_T_world[2, 3]
        x, y = int(round(float(u))), int(round(float(v)))
        if not (0 <= x < w and 0 <= y < h):
            continue
        z_true = float(depth[y, x])
        if z > 0 and z_true > 0:
            out[int(tid)] = float(z / z_true)
    return out


def make_frontend(
    seq_path: Path, camera, tracker: str, noise_px: float = 0.0, drift=False, correct=None
):
    """The front-end for ``tracker`` (``"truth"``: on the sequence's ground-truth tracks;
    ``correct``: the tracker's positions corrected by the truth, see `CorrectedTracker`)."""
    from tracker import create_tracker
    from vo_front.config import VOConfig
    from vo_front.frontend import Frontend

    if tracker != "truth":
        config = VOConfig().override([f"tracker.name={tracker}"])
        if correct is None:
            return Frontend(camera, config)
        from tracker.truth import CorrectedTracker

        real = create_tracker(tracker, config=config.tracker.selected)
        # the border fallback's KLT would move the corrected positions near the edge again
        config = config.override(["frontend.border_band=null"])
        return Frontend(camera, config, tracker=CorrectedTracker(real, seq_path, correct))
    from tracker.truth import TruthTracker

    config = VOConfig().override(["tracker.name=klt", "frontend.anchored=false"])
    truth = TruthTracker(seq_path, noise_px=noise_px, drift=drift)
    return Frontend(camera, config, tracker=truth)


def run(
    seq_path: Path,
    tracker: str,
    frames: int | None = None,
    noise_px: float = 0.0,
    drift: bool = False,
    correct: str | None = None,
) -> tuple[list[dict], dict]:
    """Per frame: index, state, median depth ratio, and new / old landmark ratios; and the
    run's trajectory metrics (ATE after Sim(3) alignment, as ``vo-front`` reports them)."""
    from synthetic.tracks import SequenceGroundTruth
    from vo_front.outputs import compute_metrics
    from vo_front.sequences import open_sequence

    seq = open_sequence(seq_path)
    truth = SequenceGroundTruth(seq_path)
    frontend = make_frontend(seq_path, seq.camera, tracker, noise_px, drift, correct)
    seen: set[int] = set()
    rows = []
    stamps, gt_poses = [], []
    for i in range(len(seq) if frames is None else min(frames, len(seq))):
        frame = seq[i]
        result = frontend.process(frame.image, frame.timestamp)
        stamps.append(result.timestamp)
        gt_poses.append(frame.gt_pose)
        ratios = depth_ratios(result, truth.depth(i))
        new = [r for t, r in ratios.items() if t not in seen]
        old = [r for t, r in ratios.items() if t in seen]
        seen.update(ratios)
        rows.append(
            {
                "frame": i,
                "state": result.state,
                "landmarks": len(ratios),
                "scale": float(np.median(list(ratios.values()))) if ratios else None,
                "new": len(new),
                "new_vs_old": float(np.median(new) / np.median(old)) if new and old else None,
            }
        )
    traj = frontend.trajectory()
    where = {float(t): k for k, t in enumerate(traj.timestamps)}
    est = np.stack([traj.poses[where[float(t)]] for t in stamps])
    return rows, compute_metrics(np.asarray(stamps), est, np.stack(gt_poses))


def table(rows: list[dict], every: int) -> str:
    lines = [
        "| frames | states | landmarks / frame | scale | change | new landmarks | new vs old |",
        "|---|---|---|---|---|---|---|",
    ]
    last = None
    for start in range(0, len(rows), every):
        part = rows[start : start + every]
        scales = [r["scale"] for r in part if r["scale"] is not None]
        ratios = [r["new_vs_old"] for r in part if r["new_vs_old"] is not None]
        scale = float(np.median(scales)) if scales else None
        cells = [
            f"{part[0]['frame']}-{part[-1]['frame']}",
            ",".join(sorted({r["state"] for r in part})),
            f"{np.mean([r['landmarks'] for r in part]):.0f}",
            f"{scale:.3f}" if scale else "-",
            f"{scale / last - 1:+.1%}" if scale and last else "-",
            str(sum(r["new"] for r in part)),
            f"{np.median(ratios):.3f}" if ratios else "-",
        ]
        lines.append("| " + " | ".join(cells) + " |")
        last = scale or last
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequence", type=Path, help="rendered sequence folder (with depth maps)")
    p.add_argument("--tracker", choices=("transformer", "klt", "truth"), default="transformer")
    p.add_argument("--noise", type=float, default=0.0, help="truth: track noise, px per axis")
    p.add_argument("--drift", action="store_true", help="truth: noise on every step (random walk)")
    p.add_argument(
        "--correct",
        choices=("all", "wrong", "small"),
        default=None,
        help="transformer / klt: replace its positions by the truth: all, only its wrong "
        "matches (> 2 px off), or only its small errors (within 2 px); it still decides "
        "which tracks live",
    )
    p.add_argument("--frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--every", type=int, default=10, help="frames per table row")
    p.add_argument("--json", type=Path, default=None, help="write the per-frame rows here")
    args = p.parse_args(argv)

    from vo_front.errors import VoFrontError

    if args.correct and args.tracker == "truth":
        p.error("--correct needs --tracker transformer or klt")
    try:
        rows, metrics = run(
            args.sequence, args.tracker, args.frames, args.noise, args.drift, args.correct
        )
    except (VoFrontError, ValueError) as exc:
        print(f"scale_drift.py: error: {exc}", file=sys.stderr)
        return 2
    print(table(rows, max(1, args.every)))
    ate, pct = metrics.get("ate_rmse"), metrics.get("ate_percent_of_path")
    if ate is not None:
        print(f"ATE {ate:.4f} m ({pct:.2f} % of the {metrics['path_length']:.2f} m path)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "sequence": str(args.sequence),
            "tracker": args.tracker,
            "noise_px": args.noise if args.tracker == "truth" else None,
            "drift": args.drift if args.tracker == "truth" else None,
            "correct": args.correct,
            "metrics": metrics,
            "frames": rows,
        }
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
