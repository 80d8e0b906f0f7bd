"""Long-run stress test: thousands of rendered frames through `Frontend.process`, memory flat.

    python experiments/long_run.py --frames 5000            # KLT, 160x120
    python experiments/long_run.py --frames 1000 --outputs  # + trajectory/tracks/metrics/.rrd
    python experiments/long_run.py --frames 1000 --outputs rerun   # only the .rrd logger
    python experiments/long_run.py --frames 500 --tracker transformer
    python experiments/long_run.py --frames 5000 --width 640 --height 480 --outputs all
    python experiments/long_run.py --frames 2000 --outputs rerun --connect 9876  # + a viewer

One scene is built once; every frame is rendered in memory from the camera path
(``SyntheticScene.render`` + the renderer's sensor noise), so nothing is written per frame
unless ``--outputs`` attaches the CLI's writers and the rerun logger (into a temporary
folder, reporting their sizes); ``--connect`` also streams the recording to a running
viewer (``rerun``, or ``rerun --serve-relay`` without a window), as ``vo-front --connect``
does. Every ``--every`` frames it samples the process RSS
(``/proc/self/status`` VmRSS), the live tracks, landmarks, the smoother's window and the
state counts, and prints a markdown table; at the end, the ATE (Sim(3)-aligned) of the
whole trajectory against the rendered path.

Memory is called flat when the RSS slope after the warm-up (a least-squares line through
the samples past ``--warmup`` frames) is below ``--max-slope`` MB per 1000 frames. The
exit status is 1 when it is not, or when any frame raised; 0 otherwise. ``--json`` writes
the samples and the verdict.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def rss_mb() -> float:
    """Resident set size of this process in MB (Linux ``/proc``; else peak RSS)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


HEADER = (
    "| frame |  RSS MB | tracks | landmarks | window KF | window lm | KFs | state        |   fps |"
    "\n|------:|--------:|-------:|----------:|----------:|----------:|----:|--------------|------:|"
)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=5000)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--profile", default="handheld", help="camera path (synthetic)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tracker", choices=("klt", "transformer"), default="klt")
    p.add_argument("--tracks", type=int, default=150, help="target live tracks")
    p.add_argument("--every", type=int, default=100, help="sample every N frames")
    p.add_argument("--warmup", type=int, default=500, help="frames before the slope fit")
    p.add_argument("--max-slope", type=float, default=5.0, help="MB per 1000 frames allowed")
    p.add_argument(
        "--outputs",
        nargs="?",
        const="all",
        choices=("all", "files", "rerun"),
        default=None,
        help="attach the CLI's observers: all (default), files (trajectory, tracks, metrics) "
        "or rerun (the .rrd logger only)",
    )
    p.add_argument(
        "--connect",
        nargs="?",
        const="",
        default=None,
        metavar="ADDR",
        help="with the .rrd logger, also stream to the viewer at ADDR (as vo-front --connect)",
    )
    p.add_argument("--json", type=Path, default=None, help="write samples and verdict here")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from synthetic import SyntheticConfig, SyntheticScene, camera_path
    from synthetic.photometric import apply_photometric
    from vo_front.config import VOConfig
    from vo_front.frontend import Frontend

    cfg = SyntheticConfig(
        frames=args.frames,
        width=args.width,
        height=args.height,
        profile=args.profile,
        seed=args.seed,
    )
    t0 = time.perf_counter()
    scene = SyntheticScene.from_config(cfg)
    path = camera_path(cfg)
    print(f"scene built in {time.perf_counter() - t0:.1f} s; load {os.getloadavg()[0]:.2f}")
    config = VOConfig().override(
        [f"tracker.name={args.tracker}", f"frontend.redetect.target_tracks={args.tracks}"]
    )
    fe = Frontend(scene.camera, config)

    observers: list = []
    tmp = None
    streamed_to = None  # the viewer the recording also went to
    if args.outputs:
        from vo_front.outputs import MetricsWriter, TracksWriter, TrajectoryWriter
        from vo_front.rerun_log import RerunLogger

        tmp = tempfile.TemporaryDirectory(prefix="long_run_")
        out = Path(tmp.name)
        if args.outputs in ("all", "files"):
            observers.append(TrajectoryWriter(out / "trajectory.txt"))
            observers.append(TracksWriter(out / "tracks.csv"))
        if args.outputs in ("all", "rerun"):
            rec = RerunLogger(
                out / "recording.rrd",
                scene.camera,
                connect=args.connect,
                on_note=lambda text: print(f"long_run: warning: {text}", flush=True),
            )
            observers.append(rec)
            streamed_to = rec.viewer
        if args.outputs in ("all", "files"):
            observers.append(MetricsWriter(out / "metrics.json"))

    states: collections.Counter = collections.Counter()
    samples: list[dict] = []
    errors: list[str] = []
    lost_at: list[int] = []
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    t_last, f_last = t_start, 0
    gt_poses: list[np.ndarray] = []
    rss0 = rss_mb()
    print(HEADER)
    for i in range(args.frames):
        t = i / cfg.fps
        pose = path.poses(np.array([t]))[0]
        img = scene.render(pose)[0]
        img = apply_photometric(img, 1.0, cfg.noise_sigma, np.random.default_rng([args.seed, i]))
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        try:
            r = fe.process(grey, t)
        except Exception as exc:  # the point of the run: report, keep going
            errors.append(f"frame {i}: {type(exc).__name__}: {exc}")
            continue
        states[r.state] += 1
        gt_poses.append(pose)
        if r.state == "lost":
            lost_at.append(i)
        for obs in observers:
            obs.on_frame(r, pose)
        if (i + 1) % args.every == 0 or i + 1 == args.frames:
            now = time.perf_counter()
            smoother = getattr(fe.odometry, "_smoother", None)
            st = smoother.stats() if smoother is not None and hasattr(smoother, "stats") else {}
            samples.append(
                {
                    "frame": i + 1,
                    "rss_mb": round(rss_mb(), 1),
                    "tracks": len(r.tracks),
                    "landmarks": len(r.landmarks),
                    "window_keyframes": st.get("keyframes"),
                    "window_landmarks": st.get("landmarks"),
                    "odometry_keyframes": len(getattr(fe.odometry, "_keyframes", ())),
                    "state": r.state,
                    "fps": round((i + 1 - f_last) / (now - t_last), 1),
                }
            )
            t_last, f_last = now, i + 1
            s = samples[-1]
            print(
                f"| {s['frame']:5d} | {s['rss_mb']:7.1f} | {s['tracks']:6d} | {s['landmarks']:9d}"
                f" | {s['window_keyframes']!s:>9} | {s['window_landmarks']!s:>9}"
                f" | {s['odometry_keyframes']:3d} | {s['state']:12s} | {s['fps']:5.1f} |",
                flush=True,
            )
    wall = time.perf_counter() - t_start
    cpu = time.process_time() - cpu_start
    traj = fe.trajectory()
    sizes = {}
    for obs in observers:
        if hasattr(obs, "finalize"):
            obs.finalize(traj)
        obs.close()
    if tmp is not None:
        sizes = {p.name: p.stat().st_size for p in Path(tmp.name).iterdir()}
        tmp.cleanup()

    ate = None
    if len(traj) == len(gt_poses) >= 3:
        from geometry.metrics import absolute_trajectory_error
        from geometry.trajectory import Trajectory

        gt = Trajectory(traj.timestamps, np.stack(gt_poses))
        try:
            res = absolute_trajectory_error(traj, gt, align="sim3")
            length = float(np.linalg.norm(np.diff(gt.positions, axis=0), axis=1).sum())
            ate = {"rmse_m": round(res.rmse, 4), "path_m": round(length, 2)}
            ate["percent_of_path"] = round(100 * res.rmse / length, 2) if length else None
        except ValueError as exc:
            ate = {"error": str(exc)}

    frames = np.array([s["frame"] for s in samples], float)
    rss = np.array([s["rss_mb"] for s in samples], float)
    fit = frames > args.warmup
    slope = float("nan")
    if fit.sum() >= 3:
        slope = float(np.polyfit(frames[fit], rss[fit], 1)[0] * 1000)
    # None: too few samples after the warm-up to judge (a short run)
    flat = bool(slope < args.max_slope) if np.isfinite(slope) else None
    verdict = {
        "frames": args.frames,
        "size": [args.width, args.height],
        "tracker": args.tracker,
        "profile": args.profile,
        "errors": errors,
        "states": dict(states),
        "lost_frames": len(lost_at),
        "first_lost": lost_at[:10],
        "trajectory_poses": len(traj),
        "ate_sim3": ate,
        "trajectory_finite": bool(np.isfinite(traj.poses).all()) if len(traj) else False,
        "rss_start_mb": round(rss0, 1),
        "rss_after_warmup_mb": float(rss[fit][0]) if fit.any() else None,
        "rss_end_mb": float(rss[-1]),
        "rss_peak_sampled_mb": float(rss.max()),
        "rss_slope_mb_per_1000_frames": round(slope, 2),
        "memory_flat": flat,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "fps": round(args.frames / wall, 1),
        "outputs": args.outputs,
        "streamed_to": streamed_to,
        "output_sizes_bytes": sizes,
        "load_average_end": round(os.getloadavg()[0], 2),
    }
    print()
    for key, value in verdict.items():
        if key != "errors":
            print(f"{key}: {value}")
    for e in errors[:10]:
        print("ERROR", e)
    if args.json:
        args.json.write_text(json.dumps({"samples": samples, "verdict": verdict}, indent=2))
    complete = verdict["trajectory_finite"] and len(traj) == args.frames
    ok = flat is not False and not errors and complete
    memory = {True: "memory flat", False: "memory grows", None: "too short to judge memory"}
    print("verdict:", ("OK" if ok else "FLAGGED"), f"({memory[flat]}, {len(errors)} errors)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
