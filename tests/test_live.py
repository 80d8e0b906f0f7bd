"""Live input: --camera / --calib / --realtime, the grabber thread, fake captures, videos."""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
import warnings

import cv2
import numpy as np
import pytest

from geometry.trajectory import read_tum
from vo_front import cli
from vo_front.errors import CalibrationError, SequenceError
from vo_front.frontend import Frontend
from vo_front.sequences import (
    LiveFrameError,
    LiveSource,
    PacedCapture,
    load_camera_yaml,
    open_camera,
    open_sequence,
)
from vo_front.sequences import live as live_module

GT_KEYS = ("ate_rmse", "rpe_trans", "rpe_rot_deg", "path_length")
W, H = 160, 120


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """(camera.yaml path, BGR frames) of a short synthetic sequence."""
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("live") / "seq"
    cfg = SyntheticConfig(frames=24, width=W, height=H, profile="forward", seed=1)
    path = render_sequence(out, cfg)
    frames = [cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR) for f in open_sequence(path)]
    return path / "camera.yaml", frames


class FakeCapture:
    """A camera yielding ``frames`` at a fixed ``fps`` (cycling through them for ``count``
    frames, endless without), then reporting the end of the stream like cv2.VideoCapture."""

    def __init__(self, frames, fps=30.0, count=None, on_read=None, fail_at=None):
        self.frames, self.fps, self.count = frames, fps, count
        self.on_read, self.fail_at = on_read, fail_at
        self.reads = 0
        self.released = False
        self._last = None

    def isOpened(self):  # noqa: N802
        return not self.released

    def read(self):
        if self.released or (self.count is not None and self.reads >= self.count):
            return False, None
        if self.fail_at is not None and self.reads >= self.fail_at:
            raise cv2.error("the device went away")
        if self._last is not None:
            time.sleep(max(0.0, self._last + 1.0 / self.fps - time.monotonic()))
        self._last = time.monotonic()
        frame = self.frames[self.reads % len(self.frames)]
        self.reads += 1
        if self.on_read is not None:
            self.on_read(self.reads)
        return True, frame.copy()

    def release(self):
        self.released = True


def _slow_frontend(monkeypatch, seconds):
    real = Frontend.process

    def process(self, image, timestamp):
        time.sleep(seconds)
        return real(self, image, timestamp)

    monkeypatch.setattr(Frontend, "process", process)


def _run(argv, capture):
    return cli.run(cli.build_parser().parse_args(argv), capture=capture)


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


def _entities(path) -> set[str]:
    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}


def _assert_every_output(out):
    for name in cli.OUTPUT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "/world/camera/image/tracks" in _entities(out / "recording.rrd")


def test_help_lists_the_live_flags():
    text = cli.build_parser().format_help()
    for flag in ("--camera", "--calib", "--realtime", "--no-realtime"):
        assert flag in text


def test_realtime_drops_the_frames_that_arrive_during_a_slow_frame(rendered, tmp_path, monkeypatch):
    calib, frames = rendered
    _slow_frontend(monkeypatch, 0.03)
    fake = FakeCapture(frames, fps=100.0, count=30)
    out = tmp_path / "run"
    argv = ["--camera", "fake", "--calib", str(calib), "--tracker", "klt", "--out", str(out)]
    _run(argv + ["--quiet", "--no-rerun", "--no-plots"], fake)
    m = _metrics(out)
    assert m["realtime"] is True and m["partial"] is False
    assert m["dropped_frames"] > 0 and m["frames"] + m["dropped_frames"] == 30
    assert m["frames"] == m["poses"] and not any(k in m for k in GT_KEYS)
    traj = read_tum(out / "trajectory.online.txt")
    assert len(traj) == m["frames"] and np.all(np.diff(traj.timestamps) > 0)
    assert fake.released


def test_offline_mode_processes_every_frame(rendered, tmp_path, monkeypatch):
    calib, frames = rendered
    _slow_frontend(monkeypatch, 0.02)
    fake = FakeCapture(frames, fps=100.0, count=20)
    out = tmp_path / "run"
    argv = ["--camera", "fake", "--calib", str(calib), "--tracker", "klt", "--out", str(out)]
    _run(argv + ["--no-realtime", "--quiet", "--no-rerun", "--no-plots"], fake)
    m = _metrics(out)
    assert m["realtime"] is False and m["frames"] == 20 and m["dropped_frames"] == 0


@pytest.mark.parametrize("how", ["ends", "fails"])
def test_a_stream_that_stops_mid_run_writes_every_output(rendered, tmp_path, capsys, how):
    calib, frames = rendered
    kwargs = {"count": 12} if how == "ends" else {"fail_at": 12}
    fake = FakeCapture(frames, fps=200.0, **kwargs)
    out = tmp_path / "run"
    argv = ["--camera", "fake", "--calib", str(calib), "--tracker", "klt", "--out", str(out)]
    _run(argv + ["--no-realtime", "--max-frames", "100"], fake)
    err = capsys.readouterr().err
    assert ("the stream ended" if how == "ends" else "the device went away") in err
    m = _metrics(out)
    assert m["frames"] == 12 and m["partial"] is False
    _assert_every_output(out)


def test_ctrl_c_ends_a_live_run_with_every_output(rendered, tmp_path, monkeypatch, capsys):
    calib, frames = rendered

    def interrupt(reads):
        if reads == 8:
            os.kill(os.getpid(), signal.SIGINT)

    fake = FakeCapture(frames, fps=30.0, on_read=interrupt)  # endless
    monkeypatch.setattr(live_module.cv2, "VideoCapture", lambda target: fake)
    out = tmp_path / "run"
    argv = ["--camera", "0", "--calib", str(calib), "--tracker", "klt", "--out", str(out)]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "camera0: stopped by Ctrl-C" in err
    m = _metrics(out)
    assert m["partial"] is False and 1 <= m["frames"] <= 8 and m["sequence"] == "0"
    assert fake.released
    _assert_every_output(out)


def test_bad_live_input_is_one_line_exit_2(rendered, tmp_path, capfd):
    calib, _ = rendered
    out = tmp_path / "o"
    cases = [
        (["--camera", "97", "--calib", str(calib)], "camera 97 cannot be opened"),
        (["--camera", "0"], "needs --calib"),
        (["--camera", "0", "--calib", str(calib), str(tmp_path)], "pass one of them"),
        ([str(tmp_path), "--calib", str(calib)], "--calib is the calibration of --camera"),
        (["--camera", "0", "--calib", str(tmp_path / "none.yaml")], "none.yaml"),
    ]
    for argv, message in cases:
        assert cli.main([*argv, "--out", str(out)]) == 2, argv
        err = capfd.readouterr().err.strip().splitlines()  # the native lines of OpenCV too
        assert len(err) == 1 and err[0].startswith("vo-front: error:"), err
        assert message in err[0]
    assert not out.exists()


def _write_video(path, frames, fps=15.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    for f in frames:
        writer.write(f)
    writer.release()


def test_video_file_as_the_sequence_runs_to_the_end(rendered, tmp_path):
    calib, frames = rendered
    folder = tmp_path / "clip"
    folder.mkdir()
    _write_video(folder / "clip.avi", frames)
    shutil.copy(calib, folder / "camera.yaml")
    out = tmp_path / "run"
    assert (
        cli.main([str(folder / "clip.avi"), "--tracker", "klt", "--out", str(out), "--quiet"]) == 0
    )
    m = _metrics(out)
    assert m["frames"] == m["poses"] == len(frames) and m["partial"] is False
    assert m["dropped_frames"] == 0 and not any(k in m for k in GT_KEYS)
    _assert_every_output(out)


def test_video_file_as_camera_is_offline_with_its_frame_times(rendered, tmp_path):
    calib, frames = rendered
    video = tmp_path / "clip.avi"
    _write_video(video, frames[:10], fps=15.0)
    out = tmp_path / "run"
    argv = ["--camera", str(video), "--calib", str(calib), "--tracker", "klt", "--out", str(out)]
    assert cli.main(argv + ["--quiet", "--no-rerun", "--no-plots"]) == 0
    m = _metrics(out)
    assert m["realtime"] is False and m["frames"] == m["sequence_frames"] == 10
    assert m["dropped_frames"] == 0 and m["sequence"] == str(video.resolve())
    ts = read_tum(out / "trajectory.online.txt").timestamps
    np.testing.assert_allclose(ts, np.arange(10) / 15.0, atol=1e-6)


def test_live_source_keeps_the_newest_frame_and_skips_bad_ones(rendered):
    calib, frames = rendered
    camera = load_camera_yaml(calib)
    small = np.zeros((H // 2, W // 2, 3), np.uint8)
    stream = [frames[0], frames[1], small, frames[2]]
    fake = FakeCapture(stream, fps=1000.0, count=4)
    t = iter([5.0, 5.0, 4.0, 6.0])  # a clock that stalls and steps back
    with LiveSource(fake, camera, name="fake", realtime=False, clock=lambda: next(t)) as src:
        items = list(src)
    assert [type(x) for x in items] == [type(items[0])] * 2 + [LiveFrameError, type(items[0])]
    stamps = [x.timestamp for x in items]
    assert stamps[0] == 5.0 and all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert "80x60" in str(items[2]) and src.ended and src.dropped == 0

    # real time: a loop that takes a frame late finds only the newest one
    fake = FakeCapture(frames, fps=1000.0, count=10)
    src = LiveSource(fake, camera, name="fake", realtime=True)
    first = src.next()
    time.sleep(0.1)  # the grabber reads the other nine meanwhile
    newest = src.next()
    assert (first.index, newest.index) == (0, 9) and src.dropped == 8
    assert src.next() is None and src.ended
    src.close()

    with pytest.raises(CalibrationError, match="80x60"):
        LiveSource(FakeCapture([small]), camera, name="fake")
    with pytest.raises(SequenceError, match="delivered no frame"):
        open_camera("fake", camera, capture=FakeCapture(frames, count=0))


def test_paced_capture_holds_a_file_to_its_frame_rate(rendered):
    _, frames = rendered
    now = [0.0]
    slept = []

    def sleep(s):
        slept.append(round(s, 6))
        now[0] += s

    paced = PacedCapture(
        FakeCapture(frames, fps=1e6, count=3), 10.0, clock=lambda: now[0], sleep=sleep
    )
    for _ in range(3):
        assert paced.read()[0]
    assert slept == [0.1, 0.1]
    now[0] += 5.0  # the reader paused: the next frame comes at once, then 0.1 s apart again
    assert not paced.read()[0] and slept == [0.1, 0.1]
