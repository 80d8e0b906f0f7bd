"""Torture suite, outputs: runs stopped mid-way keep what they computed; nothing is clobbered.

- an exception deep inside frame k (tracker, odometry, an observer) or SIGINT leaves a valid
  ``trajectory.txt`` of the frames done, ``tracks.csv`` and ``metrics.json`` of the same
  frames and a readable ``recording.rrd``;
- SIGKILL (nothing can run) still leaves whole lines and a readable ``.rrd`` up to its last
  flush;
- an existing ``--out`` is not touched without ``--overwrite``, and ``--overwrite`` replaces
  only our own files;
- tracking loss and re-initialisation are written to the recording's log.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from geometry.trajectory import read_tum
from vo_front import cli

ROOT = Path(__file__).resolve().parents[1]
N = 40


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("outputs") / "seq"
    cfg = SyntheticConfig(frames=N, width=160, height=120, profile="forward", seed=1)
    return render_sequence(out, cfg)


def chunks(path: Path) -> list:
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return list(rr.chunk.RrdReader(path).stream().to_chunks())


def rrd_frames(path: Path, entity: str = "/world/camera/image/tracks") -> set[int]:
    """Frame numbers at which ``entity`` was logged in the recording."""
    frames: set[int] = set()
    for c in chunks(path):
        if c.entity_path == entity:
            frames.update(c.to_record_batch().column("frame").to_pylist())
    return frames


def rrd_log(path: Path) -> dict[int, str]:
    out: dict[int, str] = {}
    for c in chunks(path):
        if c.entity_path == "/log":
            b = c.to_record_batch()
            texts = b.column("TextLog:text").to_pylist()
            for f, text in zip(b.column("frame").to_pylist(), texts, strict=True):
                out[f] = " ".join(text) if isinstance(text, list) else str(text)
    return out


def csv_frames(path: Path) -> set[int]:
    lines = path.read_text().splitlines()
    assert lines[0] == "frame,timestamp,id,u,v,x,y,vx,vy,age,status"
    rows = [line.split(",") for line in lines[1:]]
    assert all(len(r) == 11 for r in rows)  # whole rows only
    return {int(r[0]) for r in rows}


def check_partial(out: Path, frames_done: int) -> None:
    """Every output holds exactly frames 0 .. frames_done - 1 and is readable."""
    traj = read_tum(out / "trajectory.txt")
    assert len(traj) == frames_done and np.isfinite(traj.poses).all()
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and m["frames"] == frames_done and m["poses"] == frames_done
    assert csv_frames(out / "tracks.csv") == set(range(frames_done))
    assert rrd_frames(out / "recording.rrd") == set(range(frames_done))


def argv(sequence: Path, out: Path, *extra: str) -> list[str]:
    return [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet", *extra]


# --- exceptions inside a frame -----------------------------------------------------------
def _fail_at(k: int, exc: BaseException):
    calls = {"n": 0}

    def fail(real):
        def wrapper(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] == k:
                raise exc
            return real(*args, **kwargs)

        return wrapper

    return fail


@pytest.mark.parametrize(
    "where, exc",
    [
        ("tracker.klt.KLTTracker.track", RuntimeError("cv2 exploded")),
        ("vo_front.odometry.Odometry.update", MemoryError()),
        ("vo_front.rerun_log.RerunLogger.on_frame", ValueError("rerun refused")),
        ("vo_front.outputs.TracksWriter.on_frame", KeyboardInterrupt()),
    ],
    ids=["tracker", "odometry", "rerun", "ctrl-c"],
)
def test_exception_mid_run_keeps_the_frames_done(sequence, tmp_path, monkeypatch, where, exc):
    import importlib

    module, cls, meth = where.rsplit(".", 2)
    owner = getattr(importlib.import_module(module), cls)
    k = 12  # the 12th call fails
    monkeypatch.setattr(owner, meth, _fail_at(k, exc)(getattr(owner, meth)))
    out = tmp_path / "run"
    if isinstance(exc, KeyboardInterrupt):
        assert cli.main(argv(sequence, out)) == 130
    else:
        with pytest.raises(type(exc)):
            cli.main(argv(sequence, out))
    # KLTTracker.track is first called at frame 1 (frame 0 only detects): call k is frame k.
    frames_done = k if cls == "KLTTracker" else k - 1
    if cls in ("RerunLogger", "TracksWriter"):
        # The failing observer's frame reached the observers before it (trajectory first).
        traj = read_tum(out / "trajectory.txt")
        assert len(traj) in (frames_done, frames_done + 1)
        m = json.loads((out / "metrics.json").read_text())
        assert m["partial"] is True
        assert rrd_frames(out / "recording.rrd") >= set(range(frames_done))
        assert csv_frames(out / "tracks.csv") >= set(range(frames_done))
    else:
        check_partial(out, frames_done)


# --- signals in a real process -----------------------------------------------------------
def _start(sequence: Path, out: Path) -> subprocess.Popen:
    cmd = [sys.executable, str(ROOT / "examples" / "run_sequence.py"), *argv(sequence, out)]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)


def _wait_for_frames(proc: subprocess.Popen, out: Path, frames: int) -> None:
    csv = out / "tracks.csv"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        if csv.exists() and csv.read_text().count("\n") > 100 * frames:  # ~100 tracks/frame
            return
        time.sleep(0.02)


def test_sigint_in_a_real_process(sequence, tmp_path):
    out = tmp_path / "run"
    proc = _start(sequence, out)
    _wait_for_frames(proc, out, 12)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=90)[1]
    m = json.loads((out / "metrics.json").read_text())
    if proc.returncode == 0:  # finished before the signal: complete outputs
        assert m["partial"] is False and len(read_tum(out / "trajectory.txt")) == N
        return
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    check_partial(out, m["frames"])
    assert m["frames"] >= 12


def test_sigkill_leaves_whole_lines_and_a_readable_recording(sequence, tmp_path):
    out = tmp_path / "run"
    proc = _start(sequence, out)
    _wait_for_frames(proc, out, 22)
    proc.kill()
    proc.communicate(timeout=90)
    traj = read_tum(out / "trajectory.txt")  # whole lines only
    assert len(traj) >= 20 and np.isfinite(traj.poses).all()
    frames = csv_frames(out / "tracks.csv")
    assert frames == set(range(len(frames)))
    # The recording is flushed every 10 frames: what was flushed is readable.
    logged = rrd_frames(out / "recording.rrd")
    assert logged == set(range(len(logged))) and len(logged) >= 10


# --- the output folder -------------------------------------------------------------------
def test_existing_output_folder_is_not_overwritten(sequence, tmp_path, capsys):
    out = tmp_path / "run"
    args = argv(sequence, out, "--max-frames", "5")
    assert cli.main(args) == 0
    (out / "my_notes.txt").write_text("do not lose me\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[0] and "--overwrite" in err[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    # A bad sequence fails before --out is looked at, even with --overwrite.
    assert cli.main(argv(tmp_path / "missing", out, "--overwrite")) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # --overwrite replaces our outputs and nothing else.
    assert cli.main(argv(sequence, out, "--max-frames", "3", "--overwrite")) == 0
    assert (out / "my_notes.txt").read_text() == "do not lose me\n"
    assert len(read_tum(out / "trajectory.txt")) == 3
    # --out naming a file is refused.
    target = tmp_path / "a_file"
    target.write_text("x")
    capsys.readouterr()
    assert cli.main(argv(sequence, target)) == 2
    assert "not a folder" in capsys.readouterr().err and target.read_text() == "x"


def test_disk_full_is_a_one_line_error(sequence, tmp_path, monkeypatch, capsys):
    from vo_front import outputs

    real = outputs.TracksWriter.on_frame

    def full(self, result, gt_pose=None):
        if result.index == 5:
            raise OSError(28, "No space left on device")
        return real(self, result, gt_pose)

    monkeypatch.setattr(outputs.TracksWriter, "on_frame", full)
    out = tmp_path / "run"
    capsys.readouterr()
    rc = cli.main(argv(sequence, out, "--no-rerun"))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("vo-front: error:"), err
    assert "tracks.csv" in err[0] and "No space left" in err[0]
    assert len(read_tum(out / "trajectory.txt")) == 6  # frames 0-5 reached the trajectory
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and m["frames"] == 5


# --- what the recording says ---------------------------------------------------------------
def test_tracking_loss_and_recovery_are_in_the_recording(tmp_path):
    from synthetic import SyntheticConfig, render_sequence

    # forward motion at 160x120 builds parallax slowly: KLT's new map after the spell needs
    # ~27 frames to reach the 1.5 deg ray angle, so this sequence is longer than N
    n = 70
    seq = render_sequence(
        tmp_path / "seq",
        SyntheticConfig(frames=n, width=160, height=120, profile="forward", seed=1),
    )
    for p in sorted((seq / "rgb").iterdir())[15:20]:  # a covered lens
        cv2.imwrite(str(p), np.zeros((120, 160, 3), np.uint8))
    out = tmp_path / "run"
    assert cli.main(argv(seq, out)) == 0
    log = rrd_log(out / "recording.rrd")
    assert "[lost]" in log[15] and "no texture" in log[15] and "tracking lost" in log[15]
    assert all("no texture" in log[i] for i in range(16, 20))
    init = [i for i in range(20, n) if "initialised" in log.get(i, "")]
    assert init, log  # re-initialised after the spell, and it says so
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is False and m["frames"] == n and m["states"].get("lost", 0) >= 1
    assert csv_frames(out / "tracks.csv").isdisjoint(range(15, 20))  # no tracks while blind
    assert len(read_tum(out / "trajectory.txt")) == n
