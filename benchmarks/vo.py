"""VO benchmark: the learned tracker vs KLT through the same front-end, on real and rendered data.

    python benchmarks/vo.py [SEQ ...] [--trackers transformer,klt] [--frames 300]
                            [--size 480x360] [--profiles handheld,fast,illumination,occlusion]
                            [--seed 0[,4,5 ...]] [--config FILE] [--set KEY=VALUE ...]
                            [--cache DIR] [--out DIR] [--json OUT.json]

Without SEQ it runs the real sequences in ``../shared/data/sequences`` (skipped with a
note when absent) and rendered sequences of ``--frames`` frames per profile, rendered
once into ``--cache`` (default ``out/bench_cache``) and reused by later runs; ``--seed``
takes one seed or a comma-separated list (one sequence per profile and seed; with several,
a per-profile summary over the seeds follows the table, as one rendered sequence's ATE
swings by tens of percent with small changes).
Each (sequence, tracker) run goes through `vo_front.cli.run` (the same code path as
``vo-front``), leaving its trajectory, tracks and metrics in ``--out/<seq>__<tracker>/``;
``--config`` (a `vo_front.config.VOConfig` YAML file) and ``--set section.key=value``
reach every run, as they do ``vo-front``. Prints a markdown table; ``--json`` writes every
run's metrics.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import statistics
import subprocess
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "sequences"
REAL = ("tum_fr2_desk_20", "kitti00_0100_0119")
PROFILES = ("handheld", "fast", "illumination", "occlusion")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        msg = f"--size {text!r}: use WIDTHxHEIGHT, e.g. 480x360"
        raise argparse.ArgumentTypeError(msg) from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"--size {text!r}: at least 16x16")
    return w, h


def render_cached(cache: Path, profile: str, frames: int, size: tuple[int, int], seed: int) -> Path:
    """Render (or reuse) one synthetic sequence; returns its folder."""
    from synthetic import SyntheticConfig, render_sequence

    w, h = size
    path = cache / f"{profile}_{frames}f_{w}x{h}_s{seed}"
    if (path / "rgb.txt").exists() and (path / "groundtruth.txt").exists():
        return path
    t0 = time.perf_counter()
    cfg = SyntheticConfig(frames=frames, profile=profile, width=w, height=h, seed=seed)
    render_sequence(path, cfg)
    print(f"rendered {path.name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return path


def run_one(
    seq: Path,
    tracker: str,
    out: Path,
    max_frames: int | None = None,
    config: Path | None = None,
    overrides: Sequence[str] = (),
) -> dict:
    """One front-end run through the CLI's code path; returns its metrics."""
    from vo_front import cli

    args = cli.build_parser().parse_args(
        [str(seq), "--tracker", tracker, "--out", str(out), "--overwrite", "--no-rerun", "--quiet"]
        + ([] if config is None else ["--config", str(config)])
        + [a for text in overrides for a in ("--set", text)]
        + ([] if max_frames is None else ["--max-frames", str(max_frames)])
    )
    m = cli.run(args)
    lost = int(m.get("states", {}).get("lost", 0))
    return {**m, "sequence": seq.name, "path": str(seq), "tracker": tracker, "lost_frames": lost}


def _fmt(v, spec: str) -> str:
    return "—" if v is None else format(v, spec)


def table(rows: list[dict]) -> str:
    head = (
        "| sequence | tracker | frames | poses | lost | ATE RMSE | ATE % path | RPE trans | "
        "RPE rot (deg) | tracks/frame | tracked/frame | track length | frames/s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['sequence']} | {r['tracker']} | error: {r['error']} |" + " |" * 10)
            continue
        lines.append(
            f"| {r['sequence']} | {r['tracker']} | {r['frames']} | {r['poses']} | "
            f"{r['lost_frames']} | {_fmt(r.get('ate_rmse'), '.4f')} | "
            f"{_fmt(r.get('ate_percent_of_path'), '.2f')} | {_fmt(r.get('rpe_trans'), '.4f')} | "
            f"{_fmt(r.get('rpe_rot_deg'), '.3f')} | {r['mean_tracks']:.0f} | "
            f"{r['mean_tracked']:.0f} | {r['mean_track_length']:.1f} | {r['fps']:.1f} |"
        )
    return "\n".join(lines)


def comparison(rows: list[dict], a: str = "transformer", b: str = "klt") -> str:
    """One line per sequence: tracker ``a`` against ``b``: ATE, track length, lost frames."""
    by = {(r["sequence"], r["tracker"]): r for r in rows if "error" not in r}
    out = []
    for seq in dict.fromkeys(r["sequence"] for r in rows):
        ra, rb = by.get((seq, a)), by.get((seq, b))
        if ra is None or rb is None:
            continue
        ea, eb = ra.get("ate_rmse"), rb.get("ate_rmse")
        ate = (
            "ATE n/a"
            if ea is None or eb is None
            else (f"ATE {ea:.4f} vs {eb:.4f} ({'<=' if ea <= eb else '>'})")
        )
        la, lb = ra["mean_track_length"], rb["mean_track_length"]
        out.append(
            f"- {seq}: {ate}; track length {la:.1f} vs {lb:.1f} "
            f"({'>=' if la >= lb else '<'}); lost frames {ra['lost_frames']} vs {rb['lost_frames']}"
        )
    return "\n".join(out)


def seed_summary(rows: list[dict], a: str = "transformer", b: str = "klt") -> str:
    """Per rendered profile over its seeds: median ATE % of path of ``a`` and ``b``, on how
    many seeds ``a``'s ATE is at most ``b``'s, and lost frames summed."""
    groups: dict[str, dict[str, dict[str, dict]]] = {}
    for r in rows:
        m = re.fullmatch(r"(.+)_s(\d+)", r["sequence"])
        if m and "error" not in r and r.get("ate_percent_of_path") is not None:
            groups.setdefault(m.group(1), {}).setdefault(m.group(2), {})[r["tracker"]] = r
    lines = []
    for name, seeds in groups.items():
        pairs = [(v[a], v[b]) for v in seeds.values() if a in v and b in v]
        if len(pairs) < 2:
            continue
        med_a = statistics.median(x["ate_percent_of_path"] for x, _ in pairs)
        med_b = statistics.median(y["ate_percent_of_path"] for _, y in pairs)
        wins = sum(x["ate_rmse"] <= y["ate_rmse"] for x, y in pairs)
        lost_a = sum(x["lost_frames"] for x, _ in pairs)
        lost_b = sum(y["lost_frames"] for _, y in pairs)
        lines.append(
            f"- {name} ({len(pairs)} seeds): median ATE {med_a:.2f} vs {med_b:.2f} % of path; "
            f"{a} ATE <= {b} on {wins} of {len(pairs)}; lost frames {lost_a} vs {lost_b}"
        )
    return "\n".join(lines)


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"--seed {text!r}: use integers, e.g. 0 or 0,4,5"
        raise argparse.ArgumentTypeError(msg) from None
    if not seeds:
        raise argparse.ArgumentTypeError("--seed: give at least one seed")
    return seeds


def _weights_meta() -> dict:
    try:
        from tracker.registry import create_tracker

        return dict(getattr(create_tracker("transformer"), "meta", {}) or {})
    except Exception as exc:  # report, do not fail the benchmark over metadata
        return {"error": str(exc)}


def _git_commit() -> str:
    """HEAD, with "-dirty" when tracked files differ from it ("" outside a git checkout)."""

    def git(*cmd: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", *cmd], cwd=ROOT, capture_output=True, text=True)

    head = git("rev-parse", "HEAD")
    if head.returncode != 0:
        return ""
    dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return head.stdout.strip() + ("-dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequences", nargs="*", type=Path, help="sequences (default: real + rendered)")
    p.add_argument("--trackers", default="transformer,klt", help="comma-separated tracker names")
    p.add_argument("--frames", type=int, default=300, help="frames per rendered sequence")
    p.add_argument("--size", type=_size, default=(480, 360), help="rendered size WxH")
    p.add_argument("--profiles", default=",".join(PROFILES), help="rendered profiles")
    p.add_argument("--seed", type=_seeds, default=[0], help="rendered seed(s), e.g. 0 or 0,4,5")
    p.add_argument("--max-frames", type=int, default=None, help="cap frames per run")
    p.add_argument("--config", type=Path, default=None, metavar="FILE", help="VOConfig YAML")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting in every run, e.g. frontend.border_band=null (repeatable)",
    )
    p.add_argument("--cache", type=Path, default=ROOT / "out" / "bench_cache")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "bench_vo")
    p.add_argument("--json", type=Path, default=None, help="write all metrics here")
    p.add_argument("--no-real", action="store_true", help="skip ../shared/data sequences")
    p.add_argument("--no-rendered", action="store_true", help="skip rendered sequences")
    args = p.parse_args(argv)
    from tracker.errors import TrackerError
    from vo_front.cli import resolve_config
    from vo_front.errors import VoFrontError

    try:  # the settings every run starts from; a bad key fails here, before any run
        config = resolve_config(argparse.Namespace(**vars(args), tracker=None))
    except VoFrontError as exc:
        p.error(str(exc))
    # the code that runs: a commit made while the benchmark runs must not be recorded
    commit, started = _git_commit(), time.strftime("%Y-%m-%d %H:%M:%S")

    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    seqs: list[Path] = list(args.sequences)
    if not seqs:
        if not args.no_real:
            for name in REAL:
                if (SHARED / name).is_dir():
                    seqs.append(SHARED / name)
                else:
                    print(f"note: {SHARED / name} absent; skipped", file=sys.stderr)
        if not args.no_rendered:
            for seed in args.seed:
                for prof in [s.strip() for s in args.profiles.split(",") if s.strip()]:
                    seqs.append(render_cached(args.cache, prof, args.frames, args.size, seed))

    rows: list[dict] = []
    for seq in seqs:
        for tr in trackers:
            t0 = time.perf_counter()
            try:
                out = args.out / f"{seq.name}__{tr}"
                row = run_one(seq, tr, out, args.max_frames, args.config, args.overrides)
            except (VoFrontError, TrackerError) as exc:
                row = {"sequence": seq.name, "tracker": tr, "error": str(exc)}
            except Exception as exc:  # a bug in one run: record it, run the others
                traceback.print_exc()
                row = {"sequence": seq.name, "tracker": tr, "error": f"{type(exc).__name__}: {exc}"}
            rows.append(row)
            print(
                f"{seq.name} / {tr}: {time.perf_counter() - t0:.0f} s, "
                f"ATE {_fmt(row.get('ate_rmse'), '.4f')}",
                file=sys.stderr,
            )
    md = table(rows)
    cmp = comparison(rows)
    over_seeds = seed_summary(rows)
    print(md)
    if cmp:
        print("\ntransformer vs klt:\n" + cmp)
    if over_seeds:
        print("\nover the seeds, transformer vs klt:\n" + over_seeds)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "machine": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "rendered_size": list(args.size),
            "rendered_frames": args.frames,
            "rendered_seeds": args.seed,
            "config_file": None if args.config is None else str(args.config),
            "set": args.overrides,
            "config": config.to_dict(),
            "started": started,
            "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "transformer_weights": _weights_meta() if "transformer" in trackers else None,
            "git_commit": commit,
        }
        doc = {
            "meta": meta,
            "runs": rows,
            "table": md,
            "comparison": cmp,
            "seed_summary": over_seeds,
        }
        args.json.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
