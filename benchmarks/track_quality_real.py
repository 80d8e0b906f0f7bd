"""Track quality on real frames without depth: tracks against the ground truth's epipolar lines.

    python benchmarks/track_quality_real.py RUN_DIR SEQ [--gt-mode require|trim]
                                            [--min-baseline-steps 1.0] [--json OUT.json]

``RUN_DIR`` is the ``--out`` folder of a ``vo-front`` run on the sequence ``SEQ`` (it reads
the run's ``tracks.csv``); `benchmarks.vo` runs this measure after every run. Rendered
ground truth (`experiments/track_quality.py`) gives each track's true position; real video
has no such truth, only ground-truth poses. A point seen at ``x1`` in frame ``a`` must lie on
the epipolar line of ``x1`` in any later frame ``b``, under the relative pose ``b_T_a`` of
the ground truth. So for every observation of a live track after its first, the score is
the Sampson distance, in pixels, of the pair (first observation, current position) under
``F = K^-T [t]x R K^-1`` (``tracks.csv``'s undistorted normalised ``x, y``, in pixels of the
camera's ``K``). The Sampson distance is the first-order length of the smallest move of the
two points that puts them on each other's epipolar lines. A track that drifts along its
epipolar line goes unseen, so this measure is a lower bound on the tracking error.

Observations whose ground-truth baseline (the distance between the two camera centres) is
shorter than ``min_baseline_steps`` times the sequence's median frame-to-frame step are
skipped: there the camera has barely moved (a pause, a turn on the spot), the direction of
the translation, which orients every epipolar line, is mostly the ground truth's own noise,
and a rotation alone (``t = 0``, ``F = 0``) constrains nothing. The threshold is relative
to the sequence's own motion, so it needs no scene depth and holds in any units.

Reported per run: the share of scored observations within 1 px and within 2 px, their
median, and the share of the tracks that ended within 2 frames of their birth (seen in at
most 2 frames; tracks still alive in the run's last frame have not ended and are not
counted). The distance grows with the frames between the two observations, by the
tracker's drift and by the ground truth's own error alike; a tracker whose tracks live
longer has more observations far from their birth, so ``by_gap`` gives the same figures
per band of frames since birth, which compares like with like.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a file: the repo root holds the benchmarks package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from geometry.so3 import se3_inverse  # noqa: E402

__all__ = ["epipolar_track_quality", "read_tracks", "run_track_quality", "sampson_px"]

SHORT_TRACK_FRAMES = 2  # a track seen in at most this many frames "ends within 2 of its birth"
MIN_BASELINE_STEPS = 1.0
GAP_BANDS = ((1, 1), (2, 4), (5, 9), (10, 29), (30, None))  # frames since birth, inclusive


def read_tracks(path: str | Path) -> dict[str, np.ndarray]:
    """``tracks.csv`` of a run: ``frame`` (int), ``timestamp``, ``id`` (int), ``x``, ``y``
    (undistorted normalised), one entry per row."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
        names = ("frame", "timestamp", "id", "x", "y")
        try:
            cols = [header.index(n) for n in names]
        except ValueError:
            raise ValueError(f"{path}: not a tracks.csv (header {header})") from None
        body = f.read()
    if body.strip():
        data = np.loadtxt(io.StringIO(body), delimiter=",", usecols=cols, ndmin=2)
    else:
        data = np.zeros((0, len(names)))
    out = dict(zip(names, data.T, strict=True))
    out["frame"] = out["frame"].astype(np.int64)
    out["id"] = out["id"].astype(np.int64)
    return out


def sampson_px(F: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """Sampson distance (pixels) of each pair ``p1[k] <-> p2[k]`` (N, 2) under its own
    fundamental matrix ``F[k]`` (N, 3, 3), with ``p2^T F p1 = 0``."""
    x1 = np.concatenate([p1, np.ones((len(p1), 1))], axis=1)
    x2 = np.concatenate([p2, np.ones((len(p2), 1))], axis=1)
    Fx1 = np.einsum("nij,nj->ni", F, x1)
    Ftx2 = np.einsum("nji,nj->ni", F, x2)
    num = np.sum(x2 * Fx1, axis=1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def _skew(t: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    z = np.zeros(len(t))
    return np.stack(
        [
            np.stack([z, -t[:, 2], t[:, 1]], axis=1),
            np.stack([t[:, 2], z, -t[:, 0]], axis=1),
            np.stack([-t[:, 1], t[:, 0], z], axis=1),
        ],
        axis=1,
    )


def epipolar_track_quality(
    tracks: dict[str, np.ndarray],
    timestamps: np.ndarray,
    gt_poses: np.ndarray,
    K: np.ndarray,
    min_baseline_steps: float = MIN_BASELINE_STEPS,
) -> dict:
    """The measure of the module docstring for one run.

    ``tracks``: as `read_tracks` returns; ``timestamps`` (M,) and ``gt_poses`` (M, 4, 4)
    world_T_camera: the sequence's frames and their ground truth (a row of ``tracks`` is
    matched to the frame of the nearest timestamp, within a quarter of the shortest frame
    interval; rows of other frames are left out). ``K``: (3, 3) pinhole matrix.
    """
    ts = np.asarray(timestamps, np.float64)
    poses = np.asarray(gt_poses, np.float64)
    if len(ts) != len(poses) or len(ts) < 2:
        raise ValueError(f"need one ground-truth pose per frame and 2 frames, got {len(ts)}")
    tol = 0.25 * float(np.min(np.diff(ts)))
    near = np.clip(np.searchsorted(ts, tracks["timestamp"]), 1, len(ts) - 1)
    near = np.where(
        np.abs(ts[near - 1] - tracks["timestamp"]) <= np.abs(ts[near] - tracks["timestamp"]),
        near - 1,
        near,
    )
    keep = np.abs(ts[near] - tracks["timestamp"]) <= tol
    frame, ids = near[keep], tracks["id"][keep]
    xy = np.stack([tracks["x"][keep], tracks["y"][keep]], axis=1)
    order = np.lexsort((frame, ids))
    frame, ids, xy = frame[order], ids[order], xy[order]
    first = np.ones(len(ids), bool)
    first[1:] = ids[1:] != ids[:-1]
    start = np.maximum.accumulate(np.where(first, np.arange(len(ids)), 0))  # row of birth

    centres = poses[:, :3, 3]
    step = float(np.median(np.linalg.norm(np.diff(centres, axis=0), axis=1)))
    min_baseline = max(min_baseline_steps * step, 1e-12)
    later = ~first
    a, b = frame[start[later]], frame[later]
    rel = se3_inverse(poses[b]) @ poses[a]  # camera_b_T_camera_a
    baseline = np.linalg.norm(rel[:, :3, 3], axis=1)
    scored = baseline >= min_baseline
    Kinv = np.linalg.inv(K)
    E = _skew(rel[scored, :3, 3]) @ rel[scored, :3, :3]
    F = Kinv.T[None] @ E @ Kinv[None]
    to_px = np.array([[K[0, 0], K[0, 1]], [0.0, K[1, 1]]])
    px = xy @ to_px.T + K[:2, 2]
    d = sampson_px(F, px[start[later]][scored], px[later][scored])
    gap = (b - a)[scored]

    birth_rows = np.flatnonzero(first)
    last_rows = np.concatenate([birth_rows[1:] - 1, [len(ids) - 1]]) if len(ids) else birth_rows
    life = frame[last_rows] - frame[birth_rows] + 1
    ended = frame[last_rows] < (frame.max() if len(frame) else 0)
    by_gap = {}
    for lo, hi in GAP_BANDS:
        band = (gap >= lo) & (gap <= (hi if hi is not None else np.inf))
        name = f"{lo}" if lo == hi else f"{lo}-{hi}" if hi is not None else f"{lo}+"
        by_gap[name] = {"observations": int(band.sum()), **_shares(d[band])}
    return {
        "observations": int(len(d)),
        **_shares(d),
        "skipped_small_baseline": int(np.count_nonzero(~scored)),
        "min_baseline": min_baseline,
        "tracks": int(len(birth_rows)),
        "ended_tracks": int(np.count_nonzero(ended)),
        "short_tracks": (
            float(np.mean(life[ended] <= SHORT_TRACK_FRAMES)) if ended.any() else None
        ),
        "rows_without_frame": int(np.count_nonzero(~keep)),
        "by_gap": by_gap,
    }


def _shares(d: np.ndarray) -> dict:
    n = len(d)
    return {
        "within_1px": float(np.mean(d <= 1.0)) if n else None,
        "within_2px": float(np.mean(d <= 2.0)) if n else None,
        "median_px": float(np.median(d)) if n else None,
    }


def run_track_quality(
    run_dir: str | Path,
    sequence: str | Path,
    gt_mode: str = "require",
    max_frames: int | None = None,
    min_baseline_steps: float = MIN_BASELINE_STEPS,
) -> dict:
    """`epipolar_track_quality` of the run in ``run_dir`` on ``sequence`` (opened with
    ``gt_mode``, as the run was; ``max_frames`` as the run's). ValueError where the
    sequence has no ground truth."""
    from vo_front.sequences import open_sequence

    seq = open_sequence(sequence, gt_mode=gt_mode)
    if seq.ground_truth is None:
        raise ValueError(f"{sequence}: no ground truth, no epipolar track quality")
    n = len(seq) if max_frames is None else min(len(seq), max_frames)
    tracks = read_tracks(Path(run_dir) / "tracks.csv")
    return epipolar_track_quality(
        tracks, seq.timestamps[:n], seq.ground_truth.poses[:n], seq.camera.K, min_baseline_steps
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path, help="the --out folder of a vo-front run")
    p.add_argument("sequence", type=Path, help="the sequence that run read")
    p.add_argument("--gt-mode", choices=("require", "trim"), default="require")
    p.add_argument("--max-frames", type=int, default=None, help="the run's --max-frames")
    p.add_argument("--min-baseline-steps", type=float, default=MIN_BASELINE_STEPS)
    p.add_argument("--json", type=Path, default=None, help="write the result here")
    args = p.parse_args(argv)
    try:
        q = run_track_quality(
            args.run_dir, args.sequence, args.gt_mode, args.max_frames, args.min_baseline_steps
        )
    except (OSError, ValueError) as exc:
        print(f"track_quality_real: error: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(q, indent=2)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
