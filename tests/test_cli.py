"""The vo-front CLI: outputs, metrics keys, interrupted runs, --out collisions, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from geometry.trajectory import read_tum
from vo_front import cli
from vo_front.config import VOConfig
from vo_front.frontend import Frontend

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("frames", "poses", "fps", "mean_tracks", "mean_track_length")
GT_KEYS = ("ate_rmse", "rpe_trans", "rpe_rot_deg", "path_length")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("cli") / "seq"
    cfg = SyntheticConfig(frames=24, width=240, height=180, profile="forward", seed=1)
    return render_sequence(out, cfg)


def _entities(path) -> set[str]:
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}


def test_writes_every_output(sequence, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main([str(sequence), "--tracker", "klt", "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for k in KEYS + GT_KEYS:
        assert k in m and m[k] is not None, k
    assert m["frames"] == 24 and m["poses"] == 24 and m["partial"] is False
    assert m["mean_tracks"] > 50 and m["mean_track_length"] > 2
    assert m["path_length"] > 0 and m["ate_rmse"] < 0.1 * m["path_length"]
    assert m["final_bundle_adjustment"].startswith("final bundle adjustment: ")
    assert "focal_refined_px" not in m  # only with smoother.final_refine_focal
    traj = read_tum(out / "trajectory.txt")
    assert len(traj) == 24
    assert len(read_tum(out / "trajectory.online.txt")) == 24
    lines = (out / "tracks.csv").read_text().splitlines()
    assert lines[0] == "frame,timestamp,id,u,v,x,y,vx,vy,age,status"
    rows = [r.split(",") for r in lines[1:]]
    assert {r[0] for r in rows} == {str(i) for i in range(24)}
    assert {r[-1] for r in rows} == {"new", "tracked"}
    ents = _entities(out / "recording.rrd")
    assert {"/world/camera/image", "/world/camera/image/tracks", "/world/trajectory/00000"} <= ents
    assert "/world/ground_truth" in ents


def test_out_collision_and_overwrite(sequence, tmp_path, capsys):
    out = tmp_path / "run"
    args = [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet", "--no-rerun"]
    args += ["--max-frames", "3"]
    assert cli.main(args) == 0
    assert not (out / "recording.rrd").exists()
    capsys.readouterr()
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[0] and "--overwrite" in err[0]
    assert cli.main(args + ["--overwrite"]) == 0
    assert json.loads((out / "metrics.json").read_text())["frames"] == 3


@pytest.mark.parametrize("stop", [KeyboardInterrupt, RuntimeError])
def test_interrupted_run_leaves_valid_outputs(sequence, tmp_path, monkeypatch, stop):
    real = Frontend.process

    def process(self, image, timestamp):
        if self.frame_index == 7:
            raise stop("stop at frame 7")
        return real(self, image, timestamp)

    monkeypatch.setattr(Frontend, "process", process)
    out = tmp_path / "run"
    argv = [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet"]
    if stop is KeyboardInterrupt:
        assert cli.main(argv) == 130
    else:
        with pytest.raises(RuntimeError):
            cli.main(argv)
    traj = read_tum(out / "trajectory.txt")
    assert len(traj) == 7 and np.isfinite(traj.poses).all()
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and m["frames"] == 7
    lines = (out / "tracks.csv").read_text().splitlines()
    assert lines[-1].split(",")[0] == "6"
    assert "/world/camera/image/tracks" in _entities(out / "recording.rrd")


def test_sigterm_in_a_real_process_leaves_valid_outputs(sequence, tmp_path):
    import signal
    import time

    out = tmp_path / "run"
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "run_sequence.py"),
        str(sequence),
        "--tracker",
        "klt",
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    csv = out / "tracks.csv"
    while time.monotonic() < deadline and proc.poll() is None:
        if csv.exists() and csv.stat().st_size > 2000:  # a few frames written
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=60)[1]
    m = json.loads((out / "metrics.json").read_text())
    traj = read_tum(out / "trajectory.txt")
    if proc.returncode == 0:  # finished before the signal arrived: outputs complete
        assert m["partial"] is False and len(traj) == 24
    else:
        assert proc.returncode == 130 and "interrupted" in err
        assert m["partial"] is True and len(traj) == m["poses"] == m["frames"] >= 1
    assert "/world/camera/image/tracks" in _entities(out / "recording.rrd")


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert cli.main([str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vo-front: error:") and "missing" in err[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main([str(empty), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert not (tmp_path / "o").exists()  # nothing written for a bad sequence


def test_unreadable_frame_is_skipped(sequence, tmp_path, capsys):
    seq = tmp_path / "seq"
    shutil.copytree(sequence, seq)
    victim = sorted((seq / "rgb").iterdir())[5]
    victim.write_bytes(victim.read_bytes()[:100])  # truncated PNG
    out = tmp_path / "run"
    argv = [str(seq), "--tracker", "klt", "--out", str(out), "--no-rerun", "--max-frames", "10"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "frame 5" in err and "skipped" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 10 and m["skipped_frames"] == 1 and m["poses"] == 9


def test_builtin_synthetic_sequence(tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "SYNTHETIC_SIZE", (160, 120))
    out = tmp_path / "syn"
    argv = ["--out", str(out), "--tracker", "klt", "--synthetic-frames", "8", "--quiet"]
    assert cli.main(argv + ["--no-rerun"]) == 0
    assert (out / "sequence" / "rgb.txt").exists()
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 8 and "ate_rmse" in m


def test_console_script_and_example_wrapper():
    exe = shutil.which("vo-front")
    if exe is None:
        pytest.skip("vo-front console script not installed (pip install -e .)")
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--tracker" in r.stdout and "--max-frames" in r.stdout
    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "run_sequence.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "--no-rerun" in r.stdout


def test_gt_mode_ignore_runs_without_ground_truth(sequence, tmp_path):
    out = tmp_path / "run"
    argv = [str(sequence), "--tracker", "klt", "--out", str(out), "--no-rerun", "--quiet"]
    assert cli.main(argv + ["--max-frames", "4", "--gt-mode", "ignore"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 4 and "ate_rmse" not in m


def test_config_file_and_set_overrides_reach_the_run(sequence, tmp_path, capsys):
    """Defaults, then --config, then --tracker, then --set; the resolved settings land in
    config.yaml and in metrics.json's "config", and config.yaml runs the same again."""
    settings = tmp_path / "settings.yaml"
    settings.write_text("tracker:\n  name: klt\nfrontend:\n  redetect:\n    target_tracks: 120\n")
    out = tmp_path / "run"
    args = [str(sequence), "--quiet", "--no-rerun", "--max-frames", "4", "--out", str(out)]
    extra = ["--config", str(settings), "--set", "frontend.border_band=null"]
    assert cli.main(args + extra + ["--set", "smoother.lag_keyframes=8"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["tracker"] == "klt" and m["config"]["tracker"]["name"] == "klt"
    assert m["config"]["frontend"]["redetect"]["target_tracks"] == 120
    assert m["config"]["frontend"]["border_band"] is None
    assert m["config"]["smoother"]["lag_keyframes"] == 8
    assert m["config"]["odometry"]["min_tracks"] == VOConfig().odometry.min_tracks
    saved = VOConfig.load(out / "config.yaml")
    assert saved.to_dict() == m["config"]
    again = tmp_path / "again"
    args_again = [str(sequence), "--quiet", "--no-rerun", "--max-frames", "4"]
    assert cli.main(args_again + ["--out", str(again), "--config", str(out / "config.yaml")]) == 0
    assert (again / "trajectory.txt").read_text() == (out / "trajectory.txt").read_text()
    # --tracker beats the file, --set beats --tracker
    both = tmp_path / "both"
    argv = args_again + ["--out", str(both), "--config", str(settings), "--tracker", "transformer"]
    assert cli.main(argv + ["--set", "tracker.name=klt"]) == 0
    assert json.loads((both / "metrics.json").read_text())["tracker"] == "klt"


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--set", "frontend.no_such_key=1"], "unknown key 'frontend.no_such_key'"),
        (["--set", "frontend.anchor_max_age=soon"], "frontend.anchor_max_age"),
        (["--set", "tracker.name=orb"], "tracker.name must be"),
        (["--set", "border_band"], "expected KEY=VALUE"),
        (["--config", "missing.yaml"], "missing.yaml: cannot read it"),
    ],
)
def test_bad_settings_are_one_line_exit_2(sequence, tmp_path, capsys, flags, message):
    out = tmp_path / "run"
    assert cli.main([str(sequence), "--quiet", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vo-front: error:") and message in err and "Traceback" not in err
    assert not out.exists()  # nothing written before the settings are known to be good


def test_a_bad_config_file_names_the_file_and_key(sequence, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    for text, message in (
        ("frontend: [1, 2\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("odometry:\n  min_tracks: many\n", "odometry.min_tracks"),
        ("frontend:\n  redetect:\n    target_tracks: 0\n", "target_tracks must be >= 1"),
    ):
        bad.write_text(text)
        assert cli.main([str(sequence), "--quiet", "--config", str(bad)]) == 2
        err = capsys.readouterr().err
        assert str(bad) in err and message in err, text


def test_the_synopses_agree_with_the_parser():
    """README, vo_front/cli.py and examples/run_sequence.py show one synopsis, and it names
    only options the parser has (and all of them but the built-in sequence's and --version)."""
    import itertools
    import re

    def synopsis(text: str) -> str:
        first, *rest = text[text.index("vo-front [SEQ]") :].splitlines()
        more = itertools.takewhile(lambda line: line.strip().startswith("["), rest)
        return " ".join(" ".join([first, *more]).split())

    texts = [
        (ROOT / "README.md").read_text(),
        cli.__doc__,
        (ROOT / "examples" / "run_sequence.py").read_text(),
    ]
    shown = {synopsis(t) for t in texts}
    assert len(shown) == 1, shown
    named = set(re.findall(r"--[a-z][a-z-]*", shown.pop()))
    options = {o for a in cli.build_parser()._actions for o in a.option_strings}
    assert named <= options
    assert options - named == {
        "-h",
        "--help",
        "--version",
        "--synthetic-frames",
        "--synthetic-profile",
    }
