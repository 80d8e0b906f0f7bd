"""The VO benchmark's noise floor: how much a run moves when nothing that matters changes.

    python experiments/noise_floor.py [SEQ ...] [--profiles fast] [--seed 30[,31 ...]]
                                     [--trackers transformer] [--noise-px 0.01] [--noise-seed 1]
                                     [--baseline VO.json] [--config FILE] [--set KEY=VALUE ...]
                                     [--cache DIR] [--out DIR] [--json OUT]

Each run goes through `benchmarks.vo`'s code path twice: as it is, and with Gaussian noise
of ``--noise-px`` px per axis added to every track's undistorted position before the
odometry (default 0.01 px, a tenth of the learned tracker's median error on the rendered
sequences, drawn from ``--noise-seed``). Such a perturbation changes nothing a user would
see in a track, so whatever it does to the ATE is the pipeline's sensitivity to chance:
RANSAC samples, thresholds and keyframe decisions that flip and send a run down another path.

Prints each run's ATE (% of the path) both ways and their ratio, then per profile the
geometric mean of the ratios, the standard deviation ``sd`` of their logarithms, and the
band a change judged on ``n`` such runs must leave to stand out from chance: a geometric-
mean ratio outside exp(+-2 sd / sqrt(n)). ``--baseline`` takes the unperturbed runs from a
``benchmarks/vo.py --json`` file of the same code (and the same ``--set`` settings) instead
of running them again; ``--config`` / ``--set KEY=VALUE`` apply to every run, as in vo.py.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import re
import statistics
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if __package__ in (None, ""):  # run as a file: the repo root holds the benchmarks package
    sys.path.insert(0, str(ROOT))

from benchmarks import vo  # noqa: E402  (rendering, one run, argument types)
from vo_front import cli  # noqa: E402


@contextlib.contextmanager
def perturbed_odometry(noise_px: float, seed: int) -> Iterator[None]:
    """While active, every `Odometry.update` sees its normalised track positions with
    Gaussian noise of ``noise_px`` px per axis (at the odometry's focal length) added."""
    from vo_front.odometry import Odometry

    original = Odometry.update
    rng = np.random.default_rng(seed)

    def update(self, timestamp, track_ids, pixels, normalized):
        nrm = np.asarray(normalized, np.float64)
        nrm = nrm + rng.normal(0.0, noise_px / self.focal, nrm.shape)
        return original(self, timestamp, track_ids, pixels, nrm)

    Odometry.update = update
    try:
        yield
    finally:
        Odometry.update = original


def profile_of(sequence: str) -> str:
    """``fast_300f_480x360_s30`` -> ``fast``; any other name is its own group."""
    m = re.fullmatch(r"([a-z]+)_\d+f_\d+x\d+_s\d+", sequence)
    return m.group(1) if m else sequence


def summary(pairs: list[tuple[str, float, float]]) -> list[dict]:
    """Per profile, from (sequence, ATE, perturbed ATE): the runs, the geometric-mean ratio,
    the sd of the log ratios, the share of runs moved by more than 2x either way, and the
    band exp(+-2 sd / sqrt(n)) a change's geometric-mean ratio over n runs must leave."""
    groups: dict[str, list[float]] = {}
    for seq, a, b in pairs:
        if a > 0 and b > 0:
            groups.setdefault(profile_of(seq), []).append(math.log(b / a))
    out = []
    for name, logs in groups.items():
        sd = statistics.stdev(logs) if len(logs) > 1 else float("nan")
        half = 2.0 * sd / math.sqrt(len(logs))
        out.append(
            {
                "profile": name,
                "runs": len(logs),
                "geo_mean_ratio": math.exp(statistics.mean(logs)),
                "log_ratio_sd": sd,
                "moved_2x": sum(abs(v) > math.log(2.0) for v in logs) / len(logs),
                "band": [math.exp(-half), math.exp(half)],
            }
        )
    return out


def _baseline_rows(path: Path | None) -> dict[tuple[str, str], dict]:
    if path is None:
        return {}
    try:
        runs = json.loads(path.read_text())["runs"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"noise_floor.py: error: --baseline {path}: {exc}") from None
    return {(r["sequence"], r["tracker"]): r for r in runs if "ate_rmse" in r}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequences", nargs="*", type=Path, help="sequences (default: rendered)")
    p.add_argument("--trackers", default="transformer", help="comma-separated tracker names")
    p.add_argument("--profiles", default="fast", help="rendered profiles")
    p.add_argument("--seed", type=vo._seeds, default=[30], help="rendered seed(s), e.g. 30,31")
    p.add_argument("--frames", type=int, default=300, help="frames per rendered sequence")
    p.add_argument("--size", type=vo._size, default=(480, 360), help="rendered size WxH")
    p.add_argument("--max-frames", type=int, default=None, help="cap frames per run")
    p.add_argument("--noise-px", type=float, default=0.01, help="perturbation std (px per axis)")
    p.add_argument("--noise-seed", type=int, default=1, help="seed of the perturbation")
    p.add_argument("--baseline", type=Path, default=None, help="vo.py --json of the same code")
    cli.add_settings_arguments(p)  # --config / --set for every run, as vo.py's
    p.add_argument("--cache", type=Path, default=ROOT / "out" / "bench_cache")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "noise_floor")
    p.add_argument("--json", type=Path, default=None, help="write runs and summary here")
    args = p.parse_args(argv)
    if not args.noise_px > 0:
        p.error(f"--noise-px must be > 0, got {args.noise_px}")
    baseline = _baseline_rows(args.baseline)
    settings = (args.config, args.overrides)
    commit = vo._git_commit()  # at the start, as vo.py: a commit made meanwhile is not these runs'
    from tracker.errors import TrackerError
    from vo_front.errors import VoFrontError

    seqs = list(args.sequences) or [
        vo.render_cached(args.cache, prof.strip(), args.frames, args.size, seed)
        for seed in args.seed
        for prof in args.profiles.split(",")
        if prof.strip()
    ]
    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    rows, pairs = [], []
    print("| sequence | tracker | ATE % path | perturbed | ratio |\n|---|---|---|---|---|")
    for seq in seqs:
        for tr in trackers:
            t0 = time.perf_counter()
            try:
                plain = baseline.get((seq.name, tr))
                if plain is None:
                    out = args.out / f"{seq.name}__{tr}"
                    plain = vo.run_one(seq, tr, out, args.max_frames, *settings)
                with perturbed_odometry(args.noise_px, args.noise_seed):
                    out = args.out / f"{seq.name}__{tr}__noise"
                    noisy = vo.run_one(seq, tr, out, args.max_frames, *settings)
            except (VoFrontError, TrackerError) as exc:
                print(f"{seq.name} / {tr}: error: {exc}", file=sys.stderr)
                continue
            a, b = plain.get("ate_percent_of_path"), noisy.get("ate_percent_of_path")
            rows.append({"sequence": seq.name, "tracker": tr, "ate_percent": a, "perturbed": b})
            if a is None or b is None:
                print(f"| {seq.name} | {tr} | {vo._fmt(a, '.2f')} | {vo._fmt(b, '.2f')} | — |")
                continue
            pairs.append((seq.name, a, b))
            print(f"| {seq.name} | {tr} | {a:.2f} | {b:.2f} | {b / a:.2f} |", flush=True)
            print(f"{seq.name} / {tr}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    groups = summary(pairs)
    for g in groups:
        lo, hi = g["band"]
        print(
            f"\n- {g['profile']} ({g['runs']} runs): geometric-mean ratio "
            f"{g['geo_mean_ratio']:.2f}, sd of log ratio {g['log_ratio_sd']:.2f}, "
            f"{100 * g['moved_2x']:.0f} % of runs moved > 2x; a change over {g['runs']} such "
            f"runs stands out beyond {lo:.2f}-{hi:.2f}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        meta = {"noise_px": args.noise_px, "noise_seed": args.noise_seed, "commit": commit}
        doc = {"meta": meta, "runs": rows, "summary": groups}
        args.json.write_text(json.dumps(doc, indent=2))
    return 0 if pairs else 1


if __name__ == "__main__":
    sys.exit(main())
