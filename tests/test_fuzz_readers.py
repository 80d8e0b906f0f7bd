"""Fuzzing the sequence readers (hypothesis): every input ends in a result or a VoFrontError.

Random bytes as image files, random text (and near-valid text with random values) as
camera.yaml, rgb.txt, times.txt, groundtruth.txt, poses.txt, calib.txt and the EuRoC
files. ``max_examples`` is bounded (60, ``VO_FUZZ_EXAMPLES`` overrides it) so the whole
module runs in seconds. The regression
cases the fuzzer found first are pinned as plain tests at the end.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from geometry.camera import Camera, PinholeCamera, camera_from_dict
from vo_front.errors import CalibrationError, SequenceError, VoFrontError
from vo_front.sequences import decode_image, load_camera_yaml, open_sequence, write_camera_yaml

FUZZ = settings(  # VO_FUZZ_EXAMPLES=2000 for a deeper search than CI's
    max_examples=int(os.environ.get("VO_FUZZ_EXAMPLES", "60")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
W, H = 48, 32
CAM = PinholeCamera(W, H, 40.0, 40.0, 23.5, 15.5)
IMAGE = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _png(width: int, height: int, payload: bytes = b"\x00" * 16) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(payload))
        + chunk(b"IEND", b"")
    )


GOOD_PNG = cv2.imencode(".png", IMAGE)[1].tobytes()
GOOD_JPG = cv2.imencode(".jpg", IMAGE)[1].tobytes()

# --- strategies --------------------------------------------------------------------------
numbers = st.one_of(
    st.integers(-(10**25), 10**25).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["0", "1", "-1", "1e308", "-1e308", "1e-320", "nan", "inf", "0x10", "1_0"]),
)
tokens = st.one_of(
    numbers,
    st.text(max_size=12),
    st.sampled_from(["#", ",", "a.png", "b.png", "rgb/a.png", "x" * 300, "..", "/"]),
)
lines = st.lists(tokens, max_size=14).map(lambda t: " ".join(t))
table = st.lists(lines, max_size=8).map("\n".join)
yaml_scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10),
)
yaml_value = st.recursive(
    yaml_scalar,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=5), inner),
    max_leaves=10,
)
camera_keys = st.sampled_from(["model", "width", "height", "fx", "fy", "cx", "cy", "distortion"])


def _valid_camera() -> dict:
    return {**CAM.to_dict(), "distortion": [0.1, -0.05, 0.001, 0.0]}


def _write(path: Path, content: str | bytes) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")


def _open(root: Path, **kw):
    """open_sequence and read every frame; any non-VoFrontError escapes and fails the test."""
    try:
        seq = open_sequence(root, **kw)
    except VoFrontError:
        return None
    assert len(seq) > 0 and np.all(np.diff(seq.timestamps) > 0)
    if seq.ground_truth is not None:
        assert len(seq.ground_truth) == len(seq) and np.isfinite(seq.ground_truth.poses).all()
    for i in range(len(seq)):
        try:
            f = seq.read(i)
        except SequenceError:
            continue
        assert f.image.dtype == np.uint8 and f.image.shape == (seq.camera.height, seq.camera.width)
    return seq


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


# --- images ------------------------------------------------------------------------------
def _check_decode(path: Path) -> None:
    try:
        img = decode_image(path)
    except SequenceError as exc:
        assert str(path) in str(exc)
        return
    assert img.dtype == np.uint8 and img.ndim == 2 and img.size > 0
    assert decode_image(path, color=True).shape == (*img.shape, 3)


@FUZZ
@given(data=st.binary(max_size=2000), suffix=st.sampled_from([".png", ".jpg", ".bmp", ".tif"]))
@example(data=_png(100_000, 100_000), suffix=".png")  # over OpenCV's pixel limit
@example(data=_png(1, 0), suffix=".png")
@example(data=b"\xff\xd8" + b"\x00" * 64 + b"\xff\xd9", suffix=".jpg")
def test_random_bytes_as_an_image(base, data, suffix):
    path = base / f"img{suffix}"
    path.write_bytes(data)
    _check_decode(path)


@FUZZ
@given(
    which=st.sampled_from([GOOD_PNG, GOOD_JPG]),
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=8),
    cut=st.integers(0, 10**6),
)
def test_corrupted_real_images(base, which, flips, cut):
    data = bytearray(which)
    for pos, xor in flips:
        data[pos % len(data)] ^= xor
    data = bytes(data[: len(data) - cut % 64])
    path = base / ("corrupt.png" if which is GOOD_PNG else "corrupt.jpg")
    path.write_bytes(data)
    _check_decode(path)


@FUZZ
@given(width=st.integers(0, 2**31), height=st.integers(0, 2**31), payload=st.binary(max_size=64))
def test_png_headers_with_any_size(base, width, height, payload):
    path = base / "header.png"
    path.write_bytes(_png(width, height, payload))
    _check_decode(path)


# --- camera.yaml -------------------------------------------------------------------------
def _check_camera(path: Path) -> None:
    try:
        cam = load_camera_yaml(path)
    except CalibrationError as exc:
        assert str(path) in str(exc)
        return
    assert isinstance(cam, Camera) and cam.width > 0 and cam.height > 0
    assert np.isfinite(cam.K).all() and cam.fx > 0 and cam.fy > 0
    assert camera_from_dict(cam.to_dict()) == cam


@FUZZ
@given(text=st.text(max_size=300))
@example(text="1: 2\na: 3\n")  # mixed-type unknown keys
@example(text="fx: 2001-13-45\n")  # PyYAML raises ValueError for an impossible date
@example(text="a: &x [*x, *x]\n")
def test_random_text_as_camera_yaml(base, text):
    path = base / "camera.yaml"
    _write(path, text)
    _check_camera(path)


@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_as_camera_yaml(base, data):
    path = base / "camera.yaml"
    path.write_bytes(data)
    _check_camera(path)


@FUZZ
@given(
    changes=st.dictionaries(st.one_of(camera_keys, st.text(max_size=4)), yaml_value, max_size=4),
    drop=st.lists(camera_keys, max_size=2),
)
def test_camera_yaml_with_random_values(base, changes, drop):
    d = _valid_camera()
    d.update(changes)
    for k in drop:
        d.pop(k, None)
    path = base / "camera.yaml"
    path.write_text(yaml.safe_dump(d))
    _check_camera(path)


# --- text files of the layouts -----------------------------------------------------------
@pytest.fixture(scope="module")
def folder(base) -> Path:
    root = base / "folder"
    root.mkdir()
    for name in ("a.png", "b.png", "c.png"):
        cv2.imwrite(str(root / name), IMAGE)
    write_camera_yaml(root / "camera.yaml", CAM)
    return root


def _reset(root: Path, keep: tuple[str, ...] = ()) -> None:
    for name in ("times.txt", "groundtruth.txt", "poses.txt"):
        if name not in keep:
            (root / name).unlink(missing_ok=True)


@FUZZ
@given(text=table | st.text(max_size=200))
@example(text="0\n0.1\n0.2\n")
@example(text="0\n0.1\n0.1\n")
@example(text="inf\n1\n2\n")
def test_random_times_txt(folder, text):
    _reset(folder)
    _write(folder / "times.txt", text)
    seq = _open(folder)
    if seq is not None:
        assert len(seq) == 3


def _gt_rows(rows: list[list[float]]) -> str:
    return "\n".join(" ".join(repr(v) for v in r) for r in rows)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-2, 2)


@FUZZ
@given(
    text=table
    | st.lists(st.lists(finite_or_not, min_size=8, max_size=8), max_size=5).map(_gt_rows),
    with_times=st.booleans(),
    mode=st.sampled_from(["require", "trim", "ignore"]),
    max_dt=st.sampled_from([0.0, 0.02, 1.0, 1e9]),
)
@example(text="0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1", with_times=True,
         mode="require", max_dt=0.02)  # fmt: skip
def test_random_groundtruth_txt(folder, text, with_times, mode, max_dt):
    _reset(folder)
    if with_times:
        (folder / "times.txt").write_text("0\n1\n2\n")
    _write(folder / "groundtruth.txt", text)
    _open(folder, gt_mode=mode, gt_max_dt=max_dt)


@FUZZ
@given(
    text=table
    | st.lists(st.lists(finite_or_not, min_size=12, max_size=12), max_size=4).map(_gt_rows),
)
@example(text="1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
def test_random_poses_txt(folder, text):
    _reset(folder)
    _write(folder / "poses.txt", text)
    _open(folder)


@pytest.fixture(scope="module")
def tum(base) -> Path:
    root = base / "tum"
    (root / "rgb").mkdir(parents=True)
    for name in ("a.png", "b.png"):
        cv2.imwrite(str(root / "rgb" / name), IMAGE)
        cv2.imwrite(str(root / name), IMAGE)
    write_camera_yaml(root / "camera.yaml", CAM)
    return root


@FUZZ
@given(text=table | st.binary(max_size=200))
@example(text="0.1 a.png\n0.2 " + "b" * 300 + ".png\n")  # a name the OS rejects
@example(text="0.1 rgb/a.png\n0.2 rgb/b.png\n")
def test_random_rgb_txt(tum, text):
    _write(tum / "rgb.txt", text)
    _open(tum)


@pytest.fixture(scope="module")
def kitti(base) -> Path:
    root = base / "kitti"
    (root / "image_0").mkdir(parents=True)
    for i in range(2):
        cv2.imwrite(str(root / "image_0" / f"{i:06d}.png"), IMAGE[:, :, 0])
    return root


@FUZZ
@given(
    text=table
    | st.lists(finite_or_not, min_size=0, max_size=14).map(
        lambda v: "P0: " + " ".join(repr(x) for x in v)
    )
    | st.binary(max_size=100),
)
@example(text="P0: 40 0 23.5 0 0 40 15.5 0 0 0 1 0\n")
def test_random_calib_txt(kitti, text):
    _write(kitti / "calib.txt", text)
    _open(kitti)


@pytest.fixture(scope="module")
def euroc(base) -> Path:
    cam = base / "euroc" / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    for ns in (1000, 2000):
        cv2.imwrite(str(cam / "data" / f"{ns}.png"), IMAGE)
    return base / "euroc"


SENSOR = {
    "T_BS": {"rows": 4, "cols": 4, "data": np.eye(4).ravel().tolist()},
    "resolution": [W, H],
    "intrinsics": [40.0, 40.0, 23.5, 15.5],
    "distortion_model": "radial-tangential",
    "distortion_coefficients": [0.0, 0.0, 0.0, 0.0],
}


@FUZZ
@given(
    sensor=st.one_of(
        st.text(max_size=200),
        st.binary(max_size=100),
        st.dictionaries(st.sampled_from(sorted(SENSOR)), yaml_value, max_size=3).map(
            lambda ch: yaml.safe_dump({**SENSOR, **ch})
        ),
    ),
    csv=st.none() | table,
)
@example(sensor=b"\xff\xfe\x00", csv=None)
@example(sensor=yaml.safe_dump({**SENSOR, "resolution": [48.5, 32]}), csv=None)
@example(sensor=yaml.safe_dump(SENSOR), csv="99999999999999999999999,1000.png")
def test_random_euroc_files(euroc, sensor, csv):
    cam = euroc / "mav0" / "cam0"
    _write(cam / "sensor.yaml", sensor)
    if csv is None:
        (cam / "data.csv").unlink(missing_ok=True)
    else:
        _write(cam / "data.csv", csv)
    _open(euroc)


# --- the regressions the fuzzer found, pinned --------------------------------------------
def test_regression_camera_yaml_mixed_key_types(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text("1: 2\na: 3\n")
    with pytest.raises(CalibrationError, match=r"unknown camera key\(s\) \[1, 'a'\]"):
        load_camera_yaml(path)


def test_regression_camera_yaml_impossible_date(tmp_path):
    path = tmp_path / "camera.yaml"
    path.write_text("fx: 2001-13-45\n")
    with pytest.raises(CalibrationError, match="not valid YAML.*month"):
        load_camera_yaml(path)


def test_regression_png_over_the_pixel_limit(tmp_path):
    path = tmp_path / "huge.png"
    path.write_bytes(_png(100_000, 100_000))
    with pytest.raises(SequenceError, match=r"huge\.png could not be decoded \(OpenCV: "):
        decode_image(path)


def test_regression_index_names_the_os_rejects(tmp_path, tum):
    (tum / "rgb.txt").write_text("0.1 a.png\n0.2 " + "b" * 300 + ".png\n")
    with pytest.raises(SequenceError, match=r"rgb\.txt:2: image .* does not exist"):
        open_sequence(tum)


def test_regression_euroc_files(tmp_path, euroc):
    cam = euroc / "mav0" / "cam0"
    (cam / "data.csv").unlink(missing_ok=True)
    (cam / "sensor.yaml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(CalibrationError, match="cannot read EuRoC calibration"):
        open_sequence(euroc)
    (cam / "sensor.yaml").write_text(yaml.safe_dump({**SENSOR, "resolution": [48.5, 32]}))
    with pytest.raises(CalibrationError, match="'resolution' must be two integers"):
        open_sequence(euroc)
    (cam / "sensor.yaml").write_text(yaml.safe_dump(SENSOR))
    (cam / "data.csv").write_text("99999999999999999999999,1000.png\n")
    with pytest.raises(SequenceError, match="expected an integer timestamp in ns"):
        open_sequence(euroc)
    (cam / "data.csv").unlink()
    assert len(open_sequence(euroc)) == 2


def test_regression_overflowing_ground_truth(folder):
    from vo_front.errors import GroundTruthError

    _reset(folder)
    (folder / "times.txt").write_text("0\n1\n2\n")
    big = "1e308 1e308 1e308 1e308"
    (folder / "groundtruth.txt").write_text("".join(f"{t} 0 0 0 {big}\n" for t in range(3)))
    with pytest.raises(GroundTruthError, match="quaternion is too large to normalise"):
        open_sequence(folder)
    _reset(folder)
    (folder / "poses.txt").write_text("1e308 0 0 0 0 1e308 0 0 0 0 1e308 0\n" * 3)
    with pytest.raises(GroundTruthError, match="not a rotation matrix"):
        open_sequence(folder)
    _reset(folder)
