"""RerunLogger writes a readable .rrd with its blueprint, the entities it documents, rerun's
timeline types and point classes; --save / --connect / --serve reach it from the CLI."""

from __future__ import annotations

import socket
import warnings

import numpy as np
import pytest

from geometry.camera import PinholeCamera
from vo_front.frontend import FrameResult, Tracks
from vo_front.rerun_log import RerunConfig, RerunLogger, viewer_url
from vo_front.tracks import EndedTracks

rr = pytest.importorskip("rerun")

CAM = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)


@pytest.fixture(autouse=True)
def _no_analytics(monkeypatch):
    monkeypatch.setenv("CI", "true")


def _result(i: int, *, skipped: bool = False, keyframe: bool = False, t0: float = 0.0):
    rng = np.random.default_rng(i)
    n = 20
    pose = np.eye(4)
    pose[:3, 3] = [0.05 * i, 0.0, 0.01 * i]
    status = np.array(["tracked"] * 15 + ["new"] * 5)
    pixels = rng.uniform(0, [63, 47], (n, 2)).astype(np.float32)
    pixels[0] = [-5.0, 10.0]  # outside the 64 x 48 image
    pixels[1] = [10.0, 47.9]  # beyond the last pixel centre (47)
    landmarks = rng.normal(0, 0.3, (5, 3)) + [0, 0, 1]
    landmarks[0] = [0, 0, 500.0]  # far from the trajectory
    return FrameResult(
        index=i,
        timestamp=t0 + 0.1 * i,
        tracks=Tracks(
            ids=np.arange(n, dtype=np.int64) + i,
            pixels=pixels,
            normalized=rng.normal(0, 0.3, (n, 2)),
            velocity=np.zeros((n, 2), np.float32),
            age=np.ones(n, np.int32),
            status=status,
            confidence=np.ones(n, np.float32),
        ),
        ended=EndedTracks(
            ids=np.array([100, 101, 102], np.int64),
            pixels=np.array([[5, 5], [9, 9], [70, 9]], np.float32),
            age=np.array([3, 4, 5], np.int32),
            reason=np.array(["occluded", "outlier", "left_image"]),
        ),
        pose=None if skipped else pose,
        is_keyframe=keyframe,
        landmark_ids=np.arange(5, dtype=np.int64),
        landmarks=landmarks,
        state="skipped" if skipped else "tracking",
        message="frame skipped" if skipped else "",
        timings_ms={"prepare": 1.0, "track": 2.0, "total": 3.0},
        num_inliers=15,
        skipped=skipped,
        image=None if skipped else rng.integers(0, 255, (48, 64)).astype(np.uint8),
        tails=[rng.uniform(-10, 70, (3, 2)).astype(np.float32) for _ in range(n)],
    )


def _chunks(path, store=None) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the file has no footer (see rerun_log)
        reader = rr.chunk.RrdReader(path)
        if store == "blueprint":
            return list(reader.stream(store=reader.blueprints()[0]).to_chunks())
        return list(reader.stream().to_chunks())


def _entities(path) -> set[str]:
    return {c.entity_path for c in _chunks(path)}


def _column(path, entity: str, name: str) -> list:
    out: list = []
    for c in _chunks(path):
        if c.entity_path == entity:
            batch = c.to_record_batch()
            if name in batch.schema.names:
                out += batch.column(name).to_pylist()
    return out


def _run(path, frames: int = 6, *, t0: float = 0.0, **kwargs) -> RerunLogger:
    log = RerunLogger(path, CAM, **kwargs)
    for i in range(frames):
        gt = np.eye(4)
        gt[:3, 3] = [0.1 * i, 0.0, 0.02 * i]
        log.on_frame(_result(i, keyframe=i % 2 == 0, skipped=i == 4, t0=t0), gt_pose=gt)
    log.close()
    return log


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    log = _run(path, t0=1.3e9)  # TUM-like Unix times
    log.close()  # idempotent
    return path


def test_rrd_contains_logged_entities(recording):
    ents = _entities(recording)
    for e in (
        "/world",
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/tracks",
        "/world/camera/image/ended",
        "/world/camera/image/tails",
        "/world/trajectory/00000",
        "/world/keyframes/00000",
        "/world/landmarks",
        "/world/ground_truth",
        "/metrics/tracks",
        "/metrics/inlier_ratio",
        "/timings/track",
        "/log",
    ):
        assert e in ents, f"{e} missing from {sorted(ents)}"


def test_blueprint_lays_out_every_view(recording):
    views, timeline = [], None
    for c in _chunks(recording, "blueprint"):
        b = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in b.schema.names:
            kind = b.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            origin = b.column("ViewBlueprint:space_origin").to_pylist()[0][0]
            views.append((kind, origin))
        if c.entity_path == "/time_panel":
            timeline = b.column("TimePanelBlueprint:timeline").to_pylist()[0][0]
    assert sorted(views) == sorted(
        [
            ("2D", "/world/camera/image"),
            ("3D", "/world"),
            ("TimeSeries", "/metrics"),
            ("TimeSeries", "/metrics/inlier_ratio"),
            ("TimeSeries", "/timings"),
            ("TextLog", "/log"),
        ]
    )
    assert timeline == "frame"  # the default timeline


def test_timelines_frame_and_time_as_timestamps(recording, tmp_path):
    def time_type(path) -> str:
        for c in _chunks(path):
            if c.entity_path == "/metrics/tracks" and not c.is_static:
                assert {"frame", "time"} <= set(c.timeline_names)
                return str(c.to_record_batch().schema.field("time").type)
        raise AssertionError("no /metrics/tracks rows")

    assert time_type(recording).startswith("timestamp")  # Unix times: a date, not +15183d
    short = tmp_path / "short.rrd"
    _run(short, frames=3)  # times from 0: a duration since the start
    assert time_type(short).startswith("duration")


def test_ground_truth_and_trajectories_are_visible(recording):
    colors = _column(recording, "/world/ground_truth", "LineStrips3D:colors")
    assert colors and all(c != 0xFFFFFFFF for c in colors)  # not white
    for entity in ("/world/ground_truth", "/world/trajectory/00000"):
        radii = _column(recording, entity, "LineStrips3D:radii")
        assert radii and all(r[0] < 0 for r in radii), entity  # a width in UI points


def test_points_outside_the_image_and_far_landmarks_are_left_out(recording):
    for pts in _column(recording, "/world/camera/image/tracks", "Points2D:positions"):
        xy = np.array(pts)
        assert len(xy) == 18  # 20 tracks, 2 outside the image
        assert (xy >= -0.5).all() and (xy[:, 0] <= 63.5).all() and (xy[:, 1] <= 47.5).all()
    ended = _column(recording, "/world/camera/image/ended", "Points2D:positions")
    assert ended and all(len(p) == 2 for p in ended)  # the one that left the image is out
    for strips in _column(recording, "/world/camera/image/tails", "LineStrips2D:strips"):
        xy = np.concatenate([np.array(s) for s in strips])
        assert xy.min() >= -0.5 and xy[:, 0].max() <= 63.5 and xy[:, 1].max() <= 47.5
    landmarks = _column(recording, "/world/landmarks", "Points3D:positions")
    assert landmarks and all(len(p) == 4 for p in landmarks)  # the one 500 away is out


def test_point_classes_are_labelled(recording):
    ((context,),) = _column(recording, "/world/camera/image", "AnnotationContext:context")
    labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
    assert labels[0] == "tracked" and labels[1] == "new"
    assert "ended: occluded" in labels.values() and "ended: outlier" in labels.values()
    ids = _column(recording, "/world/camera/image/tracks", "Points2D:class_ids")
    assert {i for frame in ids for i in frame} == {0, 1}
    ended = _column(recording, "/world/camera/image/ended", "Points2D:class_ids")
    assert {labels[i] for frame in ended for i in frame} == {"ended: occluded", "ended: outlier"}


def test_rrd_readable_without_close(tmp_path):
    path = tmp_path / "partial.rrd"
    log = RerunLogger(path, CAM)
    for i in range(3):
        log.on_frame(_result(i))
    log.rec.flush()  # what happens every flush_every frames
    assert "/world/camera/image/tracks" in _entities(path)
    log.close()


def test_trajectory_is_logged_in_bounded_blocks(tmp_path):
    path = tmp_path / "blocks.rrd"
    log = RerunLogger(path, CAM, RerunConfig(trajectory_block=3, log_image=False))
    for i in range(7):
        log.on_frame(_result(i))
    log.close()
    ents = _entities(path)
    assert {"/world/trajectory/00000", "/world/trajectory/00001", "/world/trajectory/00002"} <= ents
    assert "/world/trajectory/00003" not in ents
    # Blocks join up: each starts with the previous block's last camera centre.
    assert len(log._traj.points) == 3  # block 2 holds frames 4, 5, 6
    np.testing.assert_allclose(log._traj.points[0], [0.2, 0.0, 0.04])


def test_ground_truth_pairs_are_bounded_and_span_the_run():
    from vo_front.rerun_log import _Thinned

    kept = _Thinned(8, (1,))
    for i in range(1000):
        kept.add(np.array([i]))
    rows = np.asarray(kept).ravel()
    assert 4 <= len(rows) <= 8 and rows[0] == 0 and rows[-1] >= 1000 - kept.stride
    assert (np.diff(rows) == kept.stride).all()  # evenly spread


def test_pad_tails_keeps_the_drawn_line():
    from vo_front.rerun_log import _pad_tails

    tails = [
        np.array([[0, 0], [1, 1], [2, 2]], np.float32),
        np.array([[5, 5]], np.float32),
        np.array([[7, 7], [8, 9]], np.float32),
    ]
    out = _pad_tails(tails, length=2)
    assert out.shape == (2, 2, 2)  # single-point tails dropped, tails cut to 2 points
    np.testing.assert_array_equal(out[0], [[1, 1], [2, 2]])
    out = _pad_tails(tails, length=8)
    np.testing.assert_array_equal(out[1], [[7, 7], [7, 7], [8, 9]])  # padded with its start
    assert _pad_tails([], 8).shape == (0, 2, 2)


def test_image_is_jpeg_compressed(tmp_path):
    cam = PinholeCamera(320, 240, 200.0, 200.0, 159.5, 119.5)
    res = _result(0)
    rng = np.random.default_rng(0)
    res.image = (rng.integers(0, 8, (240, 320)) + 100).astype(np.uint8)
    path = tmp_path / "img.rrd"
    log = RerunLogger(path, cam)
    for i in range(5):
        res.index = i
        log.on_frame(res)
    log.close()
    # 5 raw frames would be 5 * 76.8 kB; JPEG keeps them far smaller.
    assert path.stat().st_size < 5 * 320 * 240 * 0.6


# --- sinks: --connect / --serve ----------------------------------------------------------
def _dead_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: nothing listens there


def test_viewer_url_forms():
    assert viewer_url(None) == viewer_url("") == "rerun+http://127.0.0.1:9876/relay"
    assert viewer_url("9877") == "rerun+http://127.0.0.1:9877/relay"
    assert viewer_url("host:9000") == "rerun+http://host:9000/relay"
    assert viewer_url("rerun+https://h/relay") == "rerun+https://h/relay"


def test_connect_to_a_dead_address_notes_once_and_saves(tmp_path):
    heard: list[str] = []
    path = tmp_path / "dead.rrd"
    log = _run(path, connect=str(_dead_port()), on_note=heard.append)
    assert len(heard) == 1 and "no viewer there" in heard[0] and str(path) in heard[0]
    assert log.notes == heard and log.viewer is None
    assert "/world/camera/image/tracks" in _entities(path)


def test_connect_streams_to_a_viewer_and_survives_it_going_away(tmp_path):
    port = _dead_port()
    viewer = rr.RecordingStream("viewer_stand_in")  # a relay, as `rerun --serve-relay`
    viewer.set_sinks(rr.RelayServerSink(port=port, server_memory_limit="16MiB"))
    heard: list[str] = []
    path = tmp_path / "live.rrd"
    log = RerunLogger(
        path, CAM, RerunConfig(flush_every=1), connect=str(port), on_note=heard.append
    )
    assert log.viewer == f"rerun+http://127.0.0.1:{port}/relay" and heard == []
    for i in range(3):
        log.on_frame(_result(i))
    viewer.disconnect()  # the viewer goes away mid-run
    for i in range(3, 8):
        log.on_frame(_result(i))
    log.close()
    assert len(heard) <= 1  # at most one note, however many flushes failed
    frames = {f for f in _column(path, "/world/camera/image/tracks", "frame")}
    assert frames == set(range(8))  # the file has every frame


def test_serve_hosts_a_relay_and_the_web_viewer(tmp_path, monkeypatch):
    import vo_front.rerun_log as rl

    opened: dict = {}
    monkeypatch.setattr(rl.rr, "serve_web_viewer", lambda **kw: opened.update(kw))
    monkeypatch.setattr(rl, "_SERVE_PORT", _dead_port())
    path = tmp_path / "served.rrd"
    log = _run(path, frames=3, serve=True)
    relay = opened["connect_to"]
    assert log.serving and relay.startswith("rerun+http://127.0.0.1:") and opened["open_browser"]
    assert log.web_url.endswith("?url=" + relay.replace("+", "%2B"))
    log.close()  # the file is done, the relay still serves
    assert "/world/camera/image/tracks" in _entities(path)
    log.shutdown()


# --- the CLI -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from synthetic import SyntheticConfig, render_sequence

    out = tmp_path_factory.mktemp("cli_rerun") / "seq"
    return render_sequence(out, SyntheticConfig(frames=5, width=96, height=72, seed=1))


def _argv(sequence, out, *extra) -> list[str]:
    return [str(sequence), "--tracker", "klt", "--out", str(out), "--quiet", "--no-plots", *extra]


def test_help_lists_the_rerun_options():
    from vo_front.cli import build_parser

    text = build_parser().format_help()
    for flag in ("--save FILE", "--connect [ADDR]", "--serve", "--no-rerun"):
        assert flag in text


def test_cli_connect_to_a_dead_address_warns_once_and_saves(sequence, tmp_path, capsys):
    from vo_front import cli

    out = tmp_path / "run"
    assert cli.main(_argv(sequence, out, "--connect", str(_dead_port()))) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vo-front: warning: --connect ")
    assert "/world/camera/image/tracks" in _entities(out / "recording.rrd")


def test_cli_save_elsewhere_and_no_rerun_contradictions(sequence, tmp_path, capsys):
    from vo_front import cli

    out, rrd = tmp_path / "run", tmp_path / "elsewhere" / "x.rrd"
    assert cli.main(_argv(sequence, out, "--save", str(rrd))) == 0
    assert "/world/camera/image" in _entities(rrd) and not (out / "recording.rrd").exists()
    capsys.readouterr()
    assert cli.main(_argv(sequence, tmp_path / "b", "--no-rerun", "--connect")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--no-rerun and --connect" in err[0]


def test_cli_serve_plumbing(sequence, tmp_path, monkeypatch, capsys):
    import vo_front.rerun_log as rl
    from vo_front import cli

    opened: dict = {}
    waited: list = []
    monkeypatch.setattr(rl.rr, "serve_web_viewer", lambda **kw: opened.update(kw))
    monkeypatch.setattr(rl, "_SERVE_PORT", _dead_port())
    monkeypatch.setattr(cli, "_wait_for_stop", lambda: waited.append(True))
    shut: list = []
    real_shutdown = rl.RerunLogger.shutdown
    monkeypatch.setattr(
        rl.RerunLogger, "shutdown", lambda self: (shut.append(True), real_shutdown(self))
    )
    out = tmp_path / "run"
    assert cli.main(_argv(sequence, out, "--serve")) == 0
    err = capsys.readouterr().err
    assert opened["connect_to"].replace("+", "%2B") in err and "until Ctrl-C" in err
    assert waited == [True] and shut == [True]  # waited after the run, then stopped serving
    assert "/world/camera/image/tracks" in _entities(out / "recording.rrd")
