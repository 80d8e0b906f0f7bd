"""Torture suite, files: what a user gets from bad sequence folders, through the CLI.

Every case runs ``vo_front.cli.main`` (KLT tracker, 160x120 frames rendered once) and
checks the user-visible outcome: exit status 2 with one ``vo-front: error:`` line naming
the file, or a completed run whose outputs say which frames were skipped.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from geometry.trajectory import read_tum
from vo_front import cli
from vo_front.errors import GroundTruthError, SequenceError
from vo_front.sequences import open_sequence, write_camera_yaml

N = 10  # frames per generated sequence


@pytest.fixture(scope="module")
def rendered():
    """(camera, BGR frames, poses) of a short 160x120 forward sequence, rendered in memory."""
    from synthetic import SyntheticConfig, SyntheticScene, camera_path

    cfg = SyntheticConfig(frames=N, width=160, height=120, profile="forward", seed=3)
    scene = SyntheticScene.from_config(cfg)
    poses = camera_path(cfg).poses(np.arange(N) / cfg.fps)
    return scene.camera, [scene.render(p)[0] for p in poses], poses


def write_folder(root: Path, rendered, names: list[str] | None = None) -> list[Path]:
    camera, frames, _ = rendered
    root.mkdir(parents=True, exist_ok=True)
    names = names or [f"{i:04d}.png" for i in range(len(frames))]
    paths = []
    for name, img in zip(names, frames, strict=False):
        assert cv2.imwrite(str(root / name), img)
        paths.append(root / name)
    write_camera_yaml(root / "camera.yaml", camera)
    return paths


def run_cli(capsys, seq: Path, out: Path, *extra: str) -> tuple[int, list[str]]:
    """Exit status and the ``vo-front:`` lines on stderr (the progress bar filtered out)."""
    capsys.readouterr()
    argv = [str(seq), "--tracker", "klt", "--out", str(out), "--no-rerun", *extra]
    rc = cli.main(argv)
    text = capsys.readouterr().err.replace("\r", "\n")
    return rc, [line for line in text.splitlines() if line.startswith("vo-front:")]


def assert_one_line_error(rc: int, err: list[str], *needles: str) -> None:
    assert rc == 2, err
    err = [e for e in err if not e.startswith("vo-front: rendering")]
    assert len(err) == 1, err
    assert err[0].startswith("vo-front: error:") and "Traceback" not in err[0]
    for needle in needles:
        assert needle in err[0], (needle, err[0])


def metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


# --- folders that are not sequences ------------------------------------------------------
def test_empty_folder_and_folder_without_images(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, err = run_cli(capsys, empty, tmp_path / "o")
    assert_one_line_error(rc, err, str(empty), "holds no images")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("not an image\n")
    (junk / "camera.yaml").write_text("model: pinhole\n")
    rc, err = run_cli(capsys, junk, tmp_path / "o")
    assert_one_line_error(rc, err, str(junk), "holds no images")
    assert not (tmp_path / "o").exists()  # a bad sequence writes nothing


def test_non_image_files_mixed_in_are_ignored(tmp_path, capsys, rendered):
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    (seq / "notes.txt").write_text("recorded on a Tuesday\n")
    (seq / ".DS_Store").write_bytes(b"\x00\x01junk")
    (seq / "Thumbs.db").write_bytes(b"\xff" * 64)
    (seq / "0003.png.bak").write_bytes(b"old copy")
    (seq / "subdir.png").mkdir()  # a folder named like an image
    (seq / "subdir.png" / "0000.png").write_bytes(b"")
    assert len(open_sequence(seq)) == N
    out = tmp_path / "out"
    rc, err = run_cli(capsys, seq, out)
    assert rc == 0, err
    m = metrics(out)
    assert m["frames"] == N and m["skipped_frames"] == 0 and m["poses"] == N


# --- broken image files ------------------------------------------------------------------
def test_broken_images_mid_sequence_are_skipped_and_named(tmp_path, capsys, rendered):
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    paths[2].write_bytes(b"")  # zero bytes
    data = paths[4].read_bytes()
    paths[4].write_bytes(data[: len(data) // 3])  # truncated
    paths[6].write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4 + b"IEND\xaeB`\x82")
    jpg = seq / "0007.jpg"  # a JPEG cut short: natural sort puts it before 0007.png
    enc = cv2.imencode(".jpg", rendered[1][7])[1].tobytes()
    jpg.write_bytes(enc[: len(enc) - 50])
    out = tmp_path / "out"
    rc, err = run_cli(capsys, seq, out)
    assert rc == 0, err
    text = "\n".join(err)
    assert "0002.png is an empty (zero-byte) file" in text
    assert "0004.png is truncated" in text
    assert "0006.png could not be decoded" in text
    assert "0007.jpg is truncated" in text
    assert sum("warning" in line and "skipped" in line for line in err) == 4
    m = metrics(out)
    assert m["frames"] == N + 1 and m["skipped_frames"] == 4 and m["poses"] == N + 1 - 4
    traj = read_tum(out / "trajectory.txt")
    assert len(traj) == N + 1 - 4 and np.isfinite(traj.poses).all()
    frames_in_csv = {int(r.split(",")[0]) for r in (out / "tracks.csv").read_text().split()[1:]}
    assert frames_in_csv.isdisjoint({2, 4, 6, 7})  # skipped frames have no rows


def test_quiet_run_still_warns_about_skipped_frames(tmp_path, capsys, rendered):
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    paths[3].write_bytes(b"")
    rc, err = run_cli(capsys, seq, tmp_path / "out", "--quiet")
    assert rc == 0 and metrics(tmp_path / "out")["skipped_frames"] == 1
    assert any("0003.png" in e and "skipped" in e for e in err), err


def test_broken_first_image_is_a_one_line_error(tmp_path, capsys, rendered):
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    paths[0].write_bytes(b"")
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "0000.png", "zero-byte", "restore or remove")


def test_unreadable_image_permissions(tmp_path, capsys, rendered):
    import os

    if os.geteuid() == 0:
        pytest.skip("root reads files whatever their permissions")
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    paths[3].chmod(0)
    try:
        out = tmp_path / "out"
        rc, err = run_cli(capsys, seq, out)
        assert rc == 0 and any("0003.png" in e and "permissions" in e for e in err), err
        assert metrics(out)["skipped_frames"] == 1
    finally:
        paths[3].chmod(0o644)


# --- image formats -----------------------------------------------------------------------
def test_16bit_4channel_colour_and_grey_mixed(tmp_path, capsys, rendered):
    camera, frames, _ = rendered
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    cv2.imwrite(str(paths[1]), grey[1])  # 8-bit grey
    cv2.imwrite(str(paths[2]), grey[2].astype(np.uint16) * 257)  # 16-bit grey
    cv2.imwrite(str(paths[3]), frames[3].astype(np.uint16) * 257)  # 16-bit colour
    bgra = np.dstack([frames[4], np.full(grey[4].shape, 7, np.uint8)])  # alpha mostly clear
    cv2.imwrite(str(paths[4]), bgra)
    rgba16 = np.dstack([frames[5], np.full(grey[5].shape, 255, np.uint8)]).astype(np.uint16) * 257
    cv2.imwrite(str(paths[5]), rgba16)  # 16-bit with alpha
    s = open_sequence(seq)
    for i in range(6):
        f = s.read(i)
        assert f.image.dtype == np.uint8 and f.image.shape == (120, 160), i
        np.testing.assert_allclose(f.image.astype(int), grey[i].astype(int), atol=1, err_msg=i)
        c = s.read(i, color=True).image
        assert c.shape == (120, 160, 3) and c.dtype == np.uint8
    out = tmp_path / "out"
    rc, err = run_cli(capsys, seq, out)
    assert rc == 0, err
    m = metrics(out)
    assert m["skipped_frames"] == 0 and m["poses"] == N
    assert m["mean_tracked"] > 30  # format changes do not break tracking


def test_image_size_changes_mid_sequence(tmp_path, capsys, rendered):
    camera, frames, _ = rendered
    seq = tmp_path / "seq"
    paths = write_folder(seq, rendered)
    cv2.imwrite(str(paths[5]), cv2.resize(frames[5], (320, 240)))
    cv2.imwrite(str(paths[6]), frames[6][:100])
    out = tmp_path / "out"
    rc, err = run_cli(capsys, seq, out)
    assert rc == 0, err
    assert any("0005.png is 320x240" in e and "skipped" in e for e in err), err
    assert any("0006.png is 160x100" in e for e in err), err
    m = metrics(out)
    assert m["skipped_frames"] == 2 and m["poses"] == N - 2
    rows = (out / "tracks.csv").read_text().split()[1:]
    assert {int(r.split(",")[0]) for r in rows} == set(range(N)) - {5, 6}


# --- calibration -------------------------------------------------------------------------
CAMERA_OK = "model: pinhole\nwidth: 160\nheight: 120\nfx: 131.25\nfy: 131.25\ncx: 79.5\ncy: 59.5\n"


@pytest.mark.parametrize(
    "text, needle",
    [
        ("model: pinhole\nwidth: [160\n", "not valid YAML"),
        ("- 160\n- 120\n", "must hold a mapping"),
        ("", "must hold a mapping"),
        ("just a string", "must hold a mapping"),
        (CAMERA_OK.replace("fx: 131.25\n", ""), "missing key(s) ['fx']"),
        (CAMERA_OK.replace("fx: 131.25", "fx: fast"), "fx must be a number"),
        (CAMERA_OK.replace("fx: 131.25", "fx: '131.25'"), "fx must be a number"),
        (CAMERA_OK.replace("fx: 131.25", "fx: -131.25"), "must be positive"),
        (CAMERA_OK.replace("fx: 131.25", "fx: .nan"), "fx must be finite"),
        (CAMERA_OK.replace("fx: 131.25", "fx: [131.25]"), "fx must be a number"),
        (CAMERA_OK.replace("fx: 131.25", "fx: null"), "fx must be a number"),
        (CAMERA_OK.replace("width: 160", "width: 160.5"), "width must be a positive integer"),
        (CAMERA_OK.replace("width: 160", "width: true"), "width must be a positive integer"),
        (CAMERA_OK.replace("width: 160", "width: '160'"), "width must be a positive integer"),
        (CAMERA_OK.replace("width: 160", "width: -160"), "width must be a positive integer"),
        (CAMERA_OK.replace("model: pinhole", "model: 3"), "model must be a string"),
        (CAMERA_OK.replace("model: pinhole", "model: orthographic"), "unknown camera model"),
        (CAMERA_OK + "fxx: 1\n", "unknown camera key(s) ['fxx']"),
        (CAMERA_OK + "distortion: none\n", "distortion must be a list"),
        (CAMERA_OK + "distortion: [0.1, 0.2, 0.3]\n", "got 3 values"),
        (CAMERA_OK + "distortion: [0.1, x, 0, 0]\n", "distortion must be a list of numbers"),
        (CAMERA_OK + "distortion: {k1: 0.1}\n", "distortion must be a list"),
        (CAMERA_OK.replace("width: 160", "width: 320"), "says 320x120 but image"),
    ],
)
def test_malformed_camera_yaml(tmp_path, capsys, rendered, text, needle):
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    (seq / "camera.yaml").write_text(text)
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "camera.yaml", needle)
    assert not (tmp_path / "o").exists()


def test_binary_camera_yaml(tmp_path, capsys, rendered):
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    (seq / "camera.yaml").write_bytes(b"\xff\xfe\x00\x81 binary \x00\x9c")
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "camera.yaml")


# --- timestamps and ground truth ---------------------------------------------------------
@pytest.mark.parametrize(
    "times, needle",
    [
        ([0.0, 0.1, 0.2, 0.15], "line 4: timestamp 0.15 is before the previous one"),
        ([0.0, 0.1, 0.1, 0.3], "line 3: timestamp 0.1 duplicates the previous one"),
        ([0.0, 0.1, "nan", 0.3], "line 3: timestamp is NaN or inf"),
        ([0.0, 0.1, "0,2", 0.3], "expected one timestamp per line"),
        ([0.0, 0.1, "t=0.2", 0.3], "expected a timestamp, got 't=0.2'"),
        ([0.0, 0.1, 0.2], "3 timestamps but the sequence has 4 images"),
    ],
)
def test_bad_times_txt(tmp_path, capsys, rendered, times, needle):
    camera, frames, poses = rendered
    seq = tmp_path / "seq"
    write_folder(seq, (camera, frames[:4], poses))
    (seq / "times.txt").write_text("".join(f"{t}\n" for t in times))
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "times.txt", needle)


@pytest.mark.parametrize(
    "lines, needle",
    [
        (["0.2 x.png", "0.1 y.png"], "rgb.txt: line 3: timestamp 0.1 is before"),
        (["0.1 x.png", "0.1 y.png"], "rgb.txt: line 3: timestamp 0.1 duplicates"),
        (["0.1 x.png", "0.2 missing.png"], "missing.png does not exist"),
        (["0.1"], "expected 'timestamp filename'"),
        (["zero x.png"], "expected a timestamp, got 'zero'"),
    ],
)
def test_bad_tum_rgb_txt(tmp_path, capsys, rendered, lines, needle):
    seq = tmp_path / "tum"
    write_folder(seq, rendered, names=["x.png", "y.png"])
    (seq / "rgb.txt").write_text("# timestamp filename\n" + "\n".join(lines) + "\n")
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, needle)


def _write_gt(path: Path, stamps, poses) -> None:
    from geometry.trajectory import Trajectory, write_tum

    write_tum(path, Trajectory(stamps, poses))


def test_ground_truth_not_covering_the_frames(tmp_path, capsys, rendered):
    camera, frames, poses = rendered
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    stamps = np.arange(N) / 30.0
    (seq / "times.txt").write_text("".join(f"{t:.6f}\n" for t in stamps))
    _write_gt(seq / "groundtruth.txt", stamps[2:8], poses[2:8])  # 2 frames each side uncovered
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "groundtruth.txt", "does not cover", "4 of 10 frames")
    # The library's documented ways out: trim the uncovered ends, or ignore the ground truth.
    trimmed = open_sequence(seq, gt_mode="trim")
    assert len(trimmed) == 6 and len(trimmed.ground_truth) == 6
    np.testing.assert_allclose(trimmed.ground_truth.poses, poses[2:8], atol=1e-6)
    assert open_sequence(seq, gt_mode="ignore").ground_truth is None
    # A gap inside the ground truth cannot be trimmed away.
    keep = [0, 1, 2, 3, 6, 7, 8, 9]
    _write_gt(seq / "groundtruth.txt", stamps[keep], poses[keep])
    with pytest.raises(GroundTruthError, match="frame 4"):
        open_sequence(seq, gt_mode="trim")


def test_cli_can_trim_or_ignore_ground_truth(tmp_path, capsys, rendered):
    camera, frames, poses = rendered
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    stamps = np.arange(N) / 30.0
    (seq / "times.txt").write_text("".join(f"{t:.6f}\n" for t in stamps))
    _write_gt(seq / "groundtruth.txt", stamps[2:8], poses[2:8])
    rc, err = run_cli(capsys, seq, tmp_path / "trim", "--gt-mode", "trim")
    assert rc == 0, err
    m = metrics(tmp_path / "trim")
    assert m["frames"] == 6 and m["gt_frames"] == 6  # ground truth on each frame run
    rc, err = run_cli(capsys, seq, tmp_path / "ignore", "--gt-mode", "ignore")
    assert rc == 0, err
    m = metrics(tmp_path / "ignore")
    assert m["frames"] == N and "ate_rmse" not in m


def test_malformed_ground_truth_names_the_line(tmp_path, capsys, rendered):
    camera, frames, poses = rendered
    seq = tmp_path / "seq"
    write_folder(seq, rendered)
    (seq / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * (N - 1) + "1 0 0 0 0 1 0 0\n")
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "poses.txt", f":{N}: expected 12 numbers")
    (seq / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * (N - 1))
    rc, err = run_cli(capsys, seq, tmp_path / "o")
    assert_one_line_error(rc, err, "poses.txt", f"holds {N - 1} poses", f"{N} images")


# --- video -------------------------------------------------------------------------------
def test_video_that_ends_early(tmp_path, capsys, rendered):
    camera, frames, _ = rendered
    video = tmp_path / "clip.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    assert vw.isOpened()
    for img in frames:
        vw.write(img)
    vw.release()
    write_camera_yaml(tmp_path / "clip.yaml", camera)
    data = video.read_bytes()
    video.write_bytes(data[: int(len(data) * 0.6)])  # the container still claims N frames
    seq = open_sequence(video)
    assert len(seq) == N
    decodable = 0
    for i in range(N):
        try:
            seq.read(i)
            decodable += 1
        except SequenceError as exc:
            assert "clip.avi" in str(exc) and "could not be decoded" in str(exc)
    seq.close()
    assert 0 < decodable < N
    out = tmp_path / "out"
    rc, err = run_cli(capsys, video, out)
    assert rc == 0, err
    m = metrics(out)
    assert m["frames"] == N and m["skipped_frames"] == N - decodable
    assert m["poses"] == decodable and len(read_tum(out / "trajectory.txt")) == decodable
    assert sum("could not be decoded" in e for e in err) == N - decodable


def test_video_file_that_is_not_a_video(tmp_path, capsys, rendered):
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(b"\x00" * 1000)
    write_camera_yaml(tmp_path / "clip.yaml", rendered[0])
    rc, err = run_cli(capsys, bad, tmp_path / "o")
    assert_one_line_error(rc, err, "clip.mp4")
