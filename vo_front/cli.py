"""``vo-front`` / ``python examples/run_sequence.py``: run the front-end on a sequence.

    vo-front [SEQ] [--tracker transformer|klt] [--config FILE] [--set KEY=VALUE ...]
             [--device auto|cpu|cuda|mps] [--max-frames N] [--gt-mode require|trim|ignore]
             [--camera INDEX|URL|FILE --calib camera.yaml [--realtime | --no-realtime]]
             [--out DIR] [--overwrite] [--no-rerun] [--no-plots] [--quiet]
             [--save FILE] [--connect [ADDR]] [--serve]

SEQ is any layout `vo_front.sequences.open_sequence` reads. Without SEQ, the built-in
synthetic sequence is rendered into ``<out>/sequence/`` first and the run uses it.
``--camera`` reads live input instead (`vo_front.sequences.live`): a device index, a
stream URL or a video file, calibrated by ``--calib``. In real time (the default for a
device or stream) frames that arrive while one is processed are dropped and counted
(``dropped_frames`` in ``metrics.json``); offline (the default for a file) every frame
is processed. The run ends with the stream, or with Ctrl-C / SIGTERM, which for live
input is the normal end: every output is written, as at the end of a file.
Settings come from `vo_front.config.VOConfig`: its defaults, then ``--config`` (YAML),
then ``--tracker``, then each ``--set section.key=value``.
Outputs in ``--out`` (default ``out/<sequence name>``): ``trajectory.txt`` (TUM),
``trajectory.online.txt``, ``tracks.csv``, ``recording.rrd`` (unless ``--no-rerun``),
``config.yaml`` (the resolved settings), ``metrics.json``, and the figures
``trajectory.png`` and ``errors.png`` (unless ``--no-plots``; `vo_front.plots`).
The recording (`vo_front.rerun_log`) follows rerun's script conventions: ``--save FILE``
writes it elsewhere, ``--connect [ADDR]`` also streams it to a running viewer (nothing
listening there: one warning, and the file is still written), ``--serve`` also serves it
to rerun's web viewer, and keeps serving after the run until Ctrl-C.
Every file is written as the run goes, so a run stopped early (Ctrl-C, an error) leaves
valid outputs of the frames done, with ``"partial": true`` in ``metrics.json``. Ctrl-C
or SIGTERM stops after the current frame, so all files hold the same frames; a second
one stops at once.

Exit status: 0 done, 2 bad input (one ``vo-front: error: ...`` line, no traceback),
130 interrupted.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence as _Seq
from pathlib import Path
from typing import TYPE_CHECKING

from synthetic.errors import SyntheticError
from tracker.errors import TrackerError
from vo_front import __version__
from vo_front.errors import VoFrontError

if TYPE_CHECKING:
    from tracker.base import Tracker
    from vo_front.config import VOConfig

__all__ = [
    "OUTPUT_FILES",
    "add_settings_arguments",
    "build_parser",
    "main",
    "resolve_config",
    "run",
]

OUTPUT_FILES = (
    "trajectory.txt",
    "trajectory.online.txt",
    "tracks.csv",
    "config.yaml",
    "metrics.json",
    "recording.rrd",
    "trajectory.png",
    "errors.png",
)
SYNTHETIC_FRAMES = 150
SYNTHETIC_SIZE = (320, 240)  # width, height of the built-in sequence (keeps the main job short)
SYNTHETIC_PROFILE = "handheld"


class OutputDirError(VoFrontError, ValueError):
    """The --out directory cannot be used (exists and is not empty, or not writable)."""


class OutputWriteError(VoFrontError, OSError):
    """An output file could not be written (disk full, permissions)."""


def _call(observer, method: str, *args) -> None:
    """``observer.method(*args)``, turning an OSError into an error naming the file."""
    try:
        getattr(observer, method)(*args)
    except OSError as exc:
        where = getattr(observer, "path", type(observer).__name__)
        raise OutputWriteError(
            f"cannot write {where}: {exc.strerror or exc}; free disk space or choose "
            "another --out (the files hold the frames done so far)"
        ) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vo-front",
        description="Run the monocular VO front-end on a sequence (or the built-in synthetic one).",
    )
    p.add_argument("--version", action="version", version=f"vo-front {__version__}")
    p.add_argument(
        "sequence",
        nargs="?",
        type=Path,
        help="sequence folder or video (TUM, KITTI, EuRoC, image folder, video); "
        "omit to render and run the built-in synthetic sequence",
    )
    src = p.add_argument_group("input")
    src.add_argument(
        "--camera",
        default=None,
        metavar="INDEX|URL|FILE",
        help="read live from what OpenCV's VideoCapture opens: a device index (0), a stream "
        "URL or a video file, instead of SEQ; needs --calib; Ctrl-C ends the run",
    )
    src.add_argument(
        "--calib",
        type=Path,
        default=None,
        metavar="camera.yaml",
        help="calibration of --camera (the camera.yaml of a sequence folder, docs/data_formats.md)",
    )
    src.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="--camera in real time: frames that arrive while one is processed are dropped "
        "(dropped_frames in metrics.json; a file plays at its frame rate); the default for a "
        "device or stream. --no-realtime processes every frame; the default for a file",
    )
    src.add_argument(
        "--max-frames", type=int, default=None, metavar="N", help="stop after N frames"
    )
    src.add_argument(
        "--gt-mode",
        choices=("require", "trim", "ignore"),
        default="require",
        help="ground truth that does not cover every frame: require = error (default), "
        "trim = run only the frames it covers, ignore = run without ground truth",
    )
    src.add_argument(
        "--synthetic-frames",
        type=int,
        default=SYNTHETIC_FRAMES,
        metavar="N",
        help=f"frames of the built-in synthetic sequence (default {SYNTHETIC_FRAMES})",
    )
    src.add_argument(
        "--synthetic-profile",
        default=SYNTHETIC_PROFILE,
        metavar="NAME",
        help=f"motion profile of the built-in synthetic sequence (default {SYNTHETIC_PROFILE}; "
        "see python -m synthetic --help)",
    )
    algo = p.add_argument_group("settings")
    algo.add_argument(
        "--tracker",
        choices=("transformer", "klt"),
        default=None,
        help="keypoint tracker: transformer (the learned tracker, default) or klt "
        "(sets tracker.name)",
    )
    add_settings_arguments(algo)
    algo.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda", "mps"),
        default=None,
        help="where the learned tracker runs (sets tracker.transformer.device): auto picks "
        "CUDA, then MPS, then the CPU, and says which; a named GPU that is missing is an error",
    )
    out = p.add_argument_group("output")
    out.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder (default: out/<sequence name>)",
    )
    out.add_argument(
        "--overwrite", action="store_true", help="replace the outputs of an earlier run in --out"
    )
    out.add_argument("--no-rerun", action="store_true", help="do not write the .rrd recording")
    rec = p.add_argument_group("recording (rerun's --save / --connect / --serve)")
    rec.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the .rrd recording to FILE (default: <out>/recording.rrd)",
    )
    rec.add_argument(
        "--connect",
        nargs="?",
        const="",
        default=None,
        metavar="ADDR",
        help="also stream the recording to a running viewer (start one with `rerun`); ADDR: "
        "a port, HOST:PORT or rerun+http://HOST:PORT/relay (default: rerun's port 9876 on "
        "this machine). Nothing listening there: a warning, and the run goes on",
    )
    rec.add_argument(
        "--serve",
        action="store_true",
        help="also serve the recording to rerun's web viewer (opened in the browser when "
        "one is found; its address is printed); after the run it serves until Ctrl-C",
    )
    out.add_argument(
        "--no-plots", action="store_true", help="do not draw trajectory.png and errors.png"
    )
    out.add_argument(
        "--quiet", action="store_true", help="no progress bar or summary (warnings still shown)"
    )
    return p


def add_settings_arguments(parser) -> None:
    """``--config FILE`` and ``--set KEY=VALUE`` (repeatable) as `resolve_config` reads them;
    the benchmarks take the same two options."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="YAML file of settings (VOConfig sections: frontend, tracker, odometry, "
        "smoother); a run's --out/config.yaml is one",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one setting, e.g. --set tracker.name=klt --set frontend.border_band=null"
        " (repeatable; applied last)",
    )


def resolve_config(args: argparse.Namespace) -> VOConfig:
    """The run's settings: defaults, then ``--config``, ``--tracker``, ``--device`` and
    ``--set``."""
    from vo_front.config import VOConfig

    config = VOConfig.load(args.config) if args.config is not None else VOConfig()
    own = [f"tracker.name={args.tracker}"] if args.tracker else []
    device = getattr(args, "device", None)
    own += [f"tracker.transformer.device={device}"] if device else []
    return config.override([*own, *args.overrides])


def _check_device(config: VOConfig) -> None:
    """A learned tracker's named device that is not there fails here, before any output."""
    if config.tracker.name == "transformer":
        from tracker.runtime import select_device

        select_device(config.tracker.transformer.device)


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise OutputDirError(f"--out {out}: exists and is not a folder; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputDirError(
            f"--out {out}: folder exists and is not empty; pass --overwrite to replace "
            "an earlier run's outputs, or choose another --out"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    for name in OUTPUT_FILES:
        (out / name).unlink(missing_ok=True)


def _render_builtin(out: Path, frames: int, profile: str, quiet: bool) -> Path:
    from synthetic import SyntheticConfig, render_sequence

    seq_dir = out / "sequence"
    if seq_dir.exists():
        shutil.rmtree(seq_dir)
    w, h = SYNTHETIC_SIZE
    cfg = SyntheticConfig(frames=frames, profile=profile, width=w, height=h, seed=0)
    if not quiet:
        print(
            f"vo-front: rendering the built-in synthetic sequence ({frames} frames, "
            f"{w}x{h}) into {seq_dir}",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    path = render_sequence(seq_dir, cfg)
    if not quiet:
        print(f"vo-front: rendered in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return Path(path)


def _progress(total: int, quiet: bool):
    if quiet:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional; run without a bar
        return None
    # redraw at most every 5 s into a log file or pipe, so it does not flood it
    interval = 0.1 if sys.stderr.isatty() else 5.0
    return tqdm(
        total=total, unit="frame", dynamic_ncols=True, file=sys.stderr, mininterval=interval
    )


def run(args: argparse.Namespace, *, capture=None, tracker: Tracker | None = None) -> dict:
    """Run one sequence with parsed ``args``; returns the final metrics dict.

    ``capture``: an open capture object (``read()``, ``isOpened()``, ``release()``, like
    ``cv2.VideoCapture``) that ``--camera`` reads instead of opening its argument.
    ``tracker``: a ready `tracker.base.Tracker` to run instead of the one the settings name.
    """
    from vo_front.frontend import Frontend
    from vo_front.outputs import MetricsWriter, TracksWriter, TrajectoryWriter
    from vo_front.sequences import open_sequence

    if args.max_frames is not None and args.max_frames < 1:
        raise VoFrontError(f"--max-frames {args.max_frames}: must be a positive frame count")
    if args.synthetic_frames < 2:
        raise VoFrontError(f"--synthetic-frames {args.synthetic_frames}: use at least 2")
    _check_live_args(args)
    _check_rerun_args(args)
    config = resolve_config(args)  # fail on a bad setting before rendering or touching --out
    if tracker is None:
        _check_device(config)
    live = args.camera is not None
    if live:
        seq = _open_live(args, capture)  # fail before touching --out
        out = args.out or Path("out") / seq.name
        _check_out(out, args.overwrite)
    elif args.sequence is None:
        out = args.out or Path("out") / "synthetic"
        _check_out(out, args.overwrite)
        seq_path = _render_builtin(out, args.synthetic_frames, args.synthetic_profile, args.quiet)
        seq = open_sequence(seq_path)
    else:
        if not args.sequence.exists():
            raise VoFrontError(
                f"sequence {args.sequence}: no such file or folder; pass a sequence folder "
                "or video, or no argument for the built-in synthetic sequence"
            )
        out = args.out or Path("out") / args.sequence.resolve().name
        seq_path = args.sequence
        seq = open_sequence(seq_path, gt_mode=args.gt_mode)  # fail before touching --out
        _check_out(out, args.overwrite)
    if live:
        n, total = args.max_frames, seq.frame_count
        source = str(Path(args.camera).resolve()) if seq.frame_count else args.camera
        # a bar with an end only where the frames to come are known (a file read offline)
        expected = n if n is not None or seq.realtime else total
    else:
        n = len(seq) if args.max_frames is None else min(len(seq), args.max_frames)
        source, total = str(Path(seq_path).resolve()), len(seq)
        expected = n
    frontend = Frontend(seq.camera, config, tracker=tracker)
    device = getattr(frontend.tracker, "device", None)
    if device is not None and not args.quiet and config.tracker.transformer.device == "auto":
        where = getattr(device, "type", device)
        print(f"vo-front: the learned tracker runs on {where} (--device auto)", file=sys.stderr)

    name = seq.name if live else Path(source).name
    _call(_ConfigFile(out / "config.yaml"), "write", config)
    metrics = MetricsWriter(
        out / "metrics.json",
        extra={
            "sequence": source,
            "tracker": config.tracker.name,
            "sequence_frames": total,
            "realtime": live and seq.realtime,
            "dropped_frames": 0,
            "config": config.to_dict(),
        },
    )
    observers: list = [TrajectoryWriter(out / "trajectory.txt"), TracksWriter(out / "tracks.csv")]
    recording = None if args.no_rerun else _open_recording(args, out, seq.camera, name)
    if recording is not None:
        observers.append(recording)
    plots = None
    if not args.no_plots:
        from vo_front.plots import PlotWriter

        observers.append(plots := PlotWriter(out))
    observers.append(metrics)

    bar = _progress(expected, args.quiet)
    done = 0
    metrics.start()
    t0 = time.perf_counter()
    completed = False
    try:
        frames = _live_frames(seq, n) if live else _sequence_frames(seq, n, frontend.prefetch)
        for i, timestamp, frame in frames:
            if isinstance(frame, VoFrontError):  # unreadable / missing frame: note it, go on
                result = frontend.skip(timestamp, f"frame {i}: {frame}; skipped")
                gt = None
            else:
                result = frontend.process(frame.image, frame.timestamp)
                gt = frame.gt_pose
            if live:
                metrics.extra["dropped_frames"] = seq.dropped
            for obs in observers:
                _call(obs, "on_frame", result, gt)
            if result.skipped:
                _warn(bar, f"vo-front: warning: {result.message}")
            done += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix(
                    fps=f"{done / (time.perf_counter() - t0):.1f}",
                    tracks=len(result.tracks),
                    state=result.state,
                    **({"dropped": seq.dropped} if live and seq.realtime else {}),
                )
        if live:
            metrics.extra["dropped_frames"] = seq.dropped
            _live_end_note(bar, seq, done, n)
        note = frontend.finish()  # the whole map bundle-adjusted once
        if note:
            metrics.extra["final_bundle_adjustment"] = note
        refined = getattr(frontend.odometry, "focal_refined", None)
        if refined is not None:  # the opt-in refit moved the focal length: say so
            metrics.extra["focal_refined_px"] = refined
            _warn(
                bar,
                f"vo-front: note: the tracks fit a focal length of {refined:.1f} px better "
                f"than the camera's {frontend.odometry.focal:.1f} px; the final trajectory uses it",
            )
        trajectory = frontend.trajectory()  # smoothed poses of every processed frame
        for obs in observers:
            if hasattr(obs, "finalize"):
                _call(obs, "finalize", trajectory)
        completed = True
    finally:
        if bar is not None:
            bar.close()
        frontend.close()
        seq.close()
        for obs in observers:
            try:
                obs.close(partial=not completed)
            except Exception as exc:  # keep closing the others; report, do not mask
                print(
                    f"vo-front: warning: closing {type(obs).__name__} failed: {exc}",
                    file=sys.stderr,
                )
        for note in plots.notes if plots is not None and completed else ():
            print(f"vo-front: note: {note}", file=sys.stderr)
    if recording is not None and recording.serving:
        _serve_until_stopped(recording)
    summary = metrics.summary(partial=False)
    summary["out"] = str(out)
    return summary


def _check_rerun_args(args: argparse.Namespace) -> None:
    given = [f for f, v in (("--save", args.save), ("--connect", args.connect)) if v is not None]
    given += ["--serve"] if args.serve else []
    if args.no_rerun and given:
        raise VoFrontError(f"--no-rerun and {' / '.join(given)} contradict; pass one of them")
    if args.save is not None and args.save.is_dir():
        raise VoFrontError(f"--save {args.save}: is a folder; name the .rrd file to write")


def _open_recording(args: argparse.Namespace, out: Path, camera, name: str):
    """The rerun logger of ``--save`` / ``--connect`` / ``--serve``; its notes as warnings."""
    from vo_front.rerun_log import RerunLogger

    path = args.save if args.save is not None else out / "recording.rrd"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = exc.strerror or exc
        raise OutputWriteError(f"--save {path}: cannot create its folder ({why})") from None
    recording = RerunLogger(
        path,
        camera,
        connect=args.connect,
        serve=args.serve,
        recording_name=name,
        on_note=lambda note: print(f"vo-front: warning: {note}", file=sys.stderr),
    )
    if recording.serving:
        print(f"vo-front: web viewer at {recording.web_url}", file=sys.stderr)
    return recording


def _serve_until_stopped(recording) -> None:
    """Keep ``--serve``'s web viewer up after the run until Ctrl-C / SIGTERM."""
    print(
        f"vo-front: every output is written; the web viewer at {recording.web_url} "
        "serves the recording until Ctrl-C",
        file=sys.stderr,
    )
    _STOP.requested = False  # a live run's Ctrl-C ended the run; the next one ends this
    _wait_for_stop()
    recording.shutdown()


def _wait_for_stop() -> None:
    while not _STOP.requested:
        time.sleep(0.2)


class _ConfigFile:
    """The resolved settings, written once before the first frame (``--config`` reads it)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, config: VOConfig) -> None:
        config.save(self.path)


def _warn(bar, text: str) -> None:
    if bar is not None:
        bar.write(text, file=sys.stderr)
    else:
        print(text, file=sys.stderr)


def _guess_timestamp(seq, i: int) -> float:
    ts = getattr(seq, "timestamps", None)
    if ts is not None and i < len(ts):
        return float(ts[i])
    return float(i)


def _check_live_args(args: argparse.Namespace) -> None:
    if args.camera is None:
        if args.calib is not None:
            raise VoFrontError(
                "--calib is the calibration of --camera; a sequence reads the camera.yaml "
                "in its folder"
            )
        if args.realtime is not None:
            raise VoFrontError("--realtime / --no-realtime apply to --camera only")
        return
    if args.sequence is not None:
        raise VoFrontError(
            f"--camera {args.camera} and the sequence {args.sequence} are both given; "
            "pass one of them"
        )
    if args.calib is None:
        raise VoFrontError(
            f"--camera {args.camera} needs --calib camera.yaml, the camera's calibration "
            "(the format of a sequence folder's camera.yaml, docs/data_formats.md)"
        )


def _open_live(args: argparse.Namespace, capture=None):
    from vo_front.sequences import load_camera_yaml, open_camera

    camera = load_camera_yaml(args.calib)
    return open_camera(args.camera, camera, realtime=args.realtime, capture=capture)


def _sequence_frames(seq, n: int, prefetch=None):
    """(index, timestamp, frame) for frames 0..n-1; a frame that cannot be read is its error.

    Frame i + 1 is read before frame i is handed on and its image given to ``prefetch``
    (`Frontend.prefetch`), so that its backbone runs while frame i is processed.
    """

    def read(i: int):
        try:
            frame = seq[i]
        except VoFrontError as exc:
            return i, _guess_timestamp(seq, i), exc
        return i, frame.timestamp, frame

    ahead = None
    for i in range(n):
        _STOP.check()  # a Ctrl-C / SIGTERM since the last frame: stop here
        item = ahead or read(i)
        ahead = read(i + 1) if i + 1 < n else None
        if prefetch is not None and ahead is not None and not isinstance(ahead[2], Exception):
            prefetch(ahead[2].image)
        yield item


def _live_frames(live, n: int | None):
    """(index, timestamp, frame) of a live source until its stream ends, ``n`` frames are
    done, or Ctrl-C / SIGTERM, which ends a live run as the end of its stream would."""
    done = 0
    while n is None or done < n:
        frame = live.next(stop=lambda: _STOP.requested)
        if frame is None or _STOP.requested:
            return
        yield frame.index, frame.timestamp, frame
        done += 1


def _live_end_note(bar, live, done: int, n: int | None) -> None:
    dropped = f", {live.dropped} dropped" if live.realtime else ""
    if _STOP.requested:
        why = "stopped by Ctrl-C / SIGTERM"
    elif live.error is not None:
        why = f"the capture failed ({live.error})"
    elif n is not None and done >= n:
        return
    else:
        why = "the stream ended"
    _warn(bar, f"vo-front: note: {live.name}: {why} after {done} frames{dropped}")


def _print_summary(m: dict) -> None:
    parts = [
        f"{m['frames']} frames",
        f"{m['poses']} poses",
        f"{m['fps']:.1f} frames/s",
        f"{m['mean_tracks']:.0f} tracks/frame",
        f"mean track length {m['mean_track_length']:.1f}",
    ]
    if m.get("realtime"):
        parts.insert(1, f"{m['dropped_frames']} dropped")
    if m.get("ate_rmse") is not None:
        parts.append(f"ATE {m['ate_rmse']:.4f} (path {m['path_length']:.2f})")
        parts.append(f"RPE {m['rpe_trans']:.4f} / {m['rpe_rot_deg']:.3f} deg")
    print("vo-front: " + ", ".join(parts), file=sys.stderr)
    print(f"vo-front: outputs in {m['out']}", file=sys.stderr)


class _StopRequest:
    """SIGINT / SIGTERM handler that stops the run between frames, so every output file
    holds the same frames; a second signal interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt

    def __enter__(self) -> _StopRequest:
        self.requested = False
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    self._previous[sig] = signal.signal(sig, self._handle)
                except (ValueError, OSError):  # not allowed here (embedded interpreter)
                    pass
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


_STOP = _StopRequest()


def main(argv: _Seq[str] | None = None) -> int:
    """Console entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        with _STOP:
            metrics = run(args)
    except (VoFrontError, TrackerError, SyntheticError) as exc:
        print(f"vo-front: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the environment (disk, permissions), not the input
        name = f" {exc.filename}" if exc.filename else ""
        print(f"vo-front: error:{name} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "vo-front: interrupted; the outputs hold the frames done (metrics.json "
            'has "partial": true)',
            file=sys.stderr,
        )
        return 130
    if not args.quiet:
        _print_summary(metrics)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
