"""Torture suite, model: bad checkpoints and bad tracker input.

A missing, empty, truncated, foreign or malicious checkpoint ends in `CheckpointError`
naming the file, through every way a user loads one (`LearnedTracker`, `create_tracker`,
`Frontend`); a pickle with code in it is refused, never run (``weights_only=True``).
NaN / inf / out-of-image points get the INVALID status from both trackers.
"""

from __future__ import annotations

import os
import pickle
import zipfile

import numpy as np
import pytest
import torch

from geometry.camera import PinholeCamera
from tracker import create_tracker
from tracker.base import TrackStatus
from tracker.errors import CheckpointError, TrackerInputError
from tracker.learned import LearnedTracker, shipped_weights
from vo_front.config import ConfigError, VOConfig
from vo_front.frontend import Frontend


# --- checkpoints -------------------------------------------------------------------------
def _expect_checkpoint_error(path, match: str) -> CheckpointError:
    with pytest.raises(CheckpointError, match=match) as info:
        LearnedTracker(weights=str(path))
    assert str(path) in str(info.value)  # names the file
    with pytest.raises(CheckpointError):
        create_tracker("transformer", weights=str(path))
    cam = PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5)
    with pytest.raises(CheckpointError):
        Frontend(cam, VOConfig().override([f"tracker.transformer.weights={path}"]))
    assert issubclass(CheckpointError, ValueError)
    return info.value


def test_missing_checkpoint(tmp_path):
    _expect_checkpoint_error(tmp_path / "nowhere.pt", "file not found")
    folder = tmp_path / "a_folder.pt"
    folder.mkdir()
    _expect_checkpoint_error(folder, "file not found")


def test_empty_and_truncated_checkpoints(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    _expect_checkpoint_error(empty, "cannot be read")
    data = shipped_weights().read_bytes()
    for frac in (0.01, 0.5, 0.99):
        cut = tmp_path / f"cut{int(frac * 100)}.pt"
        cut.write_bytes(data[: int(len(data) * frac)])
        _expect_checkpoint_error(cut, "truncated, corrupted")


def test_corrupted_checkpoint_bytes(tmp_path):
    data = bytearray(shipped_weights().read_bytes())
    rng = np.random.default_rng(0)
    for k in rng.integers(1000, len(data) - 1000, 200):  # flip bytes inside the zip
        data[k] ^= 0xFF
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(bytes(data))
    # Tensor payloads carry no checksum: a flipped weight may still load. What must hold
    # is that the result is a CheckpointError or a working tracker, never another error.
    try:
        tr = LearnedTracker(weights=str(bad))
    except CheckpointError as exc:
        assert "flipped.pt" in str(exc)
    else:
        f = tr.prepare(np.zeros((64, 64), np.uint8))
        assert f.shape == (64, 64)


def test_wrong_checkpoints(tmp_path):
    text = tmp_path / "notes.pt"
    text.write_text("these are not weights\n")
    _expect_checkpoint_error(text, "cannot be read")
    foreign = tmp_path / "state_dict.pt"
    torch.save({"conv.weight": torch.zeros(3, 3)}, foreign)
    _expect_checkpoint_error(foreign, "not a vo_front tracker checkpoint")
    listed = tmp_path / "list.pt"
    torch.save([1, 2, 3], listed)
    _expect_checkpoint_error(listed, "not a vo_front tracker checkpoint")
    blob = torch.load(shipped_weights(), map_location="cpu", weights_only=True)
    newer = tmp_path / "v2.pt"
    torch.save({**blob, "version": 2}, newer)
    _expect_checkpoint_error(newer, "version 2, expected 1")
    odd = tmp_path / "bad_config.pt"
    torch.save({**blob, "config": {"model": {"d_model": "wide"}}}, odd)
    _expect_checkpoint_error(odd, "bad_config.pt")
    other = tmp_path / "other_arch.pt"
    torch.save({**blob, "config": {**blob["config"], "model": {"num_layers": 7}}}, other)
    _expect_checkpoint_error(other, "do not fit this architecture")
    no_backbone = tmp_path / "no_backbone.pt"
    torch.save({**blob, "backbone": None}, no_backbone)
    _expect_checkpoint_error(no_backbone, "holds no backbone weights")
    zipped = tmp_path / "archive.pt"  # a zip that is not a torch archive
    with zipfile.ZipFile(zipped, "w") as z:
        z.writestr("readme.txt", "hello")
    _expect_checkpoint_error(zipped, "cannot be read")


class _Payload:
    """Unpickling this runs ``open(marker, "w")``: it creates the marker file."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


class _ShellPayload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("payload", [_Payload, _ShellPayload])
def test_malicious_pickle_is_refused_not_run(tmp_path, payload):
    # The payload is live: plain unpickling creates the marker.
    probe = tmp_path / "probe_marker"
    made = pickle.loads(pickle.dumps(payload(str(probe))))
    getattr(made, "close", lambda: None)()  # open() returned a file object
    assert probe.exists()
    marker = tmp_path / "pwned_marker"
    blob = torch.load(shipped_weights(), map_location="cpu", weights_only=True)
    evil_zip = tmp_path / "evil.pt"  # torch's zip format, a valid checkpoint + the payload
    torch.save({**blob, "meta": {"note": payload(str(marker))}}, evil_zip)
    evil_raw = tmp_path / "evil_raw.pt"  # a bare pickle (torch's legacy format)
    raw = {"format": "vo_front.tracker", "x": payload(str(marker))}
    evil_raw.write_bytes(pickle.dumps(raw, protocol=2))
    for path in (evil_zip, evil_raw):
        err = _expect_checkpoint_error(path, "cannot be read")
        assert path.name in str(err)
        assert not marker.exists(), f"{path.name}: the pickle's code was executed"


# --- points and images given to the trackers ---------------------------------------------
@pytest.fixture(scope="module")
def images():
    import cv2

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (96, 128), dtype=np.uint8), (5, 5), 0)
    return img, np.roll(img, 2, axis=1)


@pytest.fixture(scope="module")
def trackers():
    return {"klt": create_tracker("klt"), "transformer": create_tracker("transformer")}


@pytest.mark.parametrize("name", ["klt", "transformer"])
def test_non_finite_and_outside_points_are_invalid(trackers, images, name):
    tr = trackers[name]
    a, b = tr.prepare(images[0]), tr.prepare(images[1])
    pts = np.array(
        [
            [40.0, 40.0],  # fine
            [np.nan, 10.0],
            [10.0, np.inf],
            [-np.inf, -np.inf],
            [-50.0, 20.0],  # outside image 1
            [20.0, 1e9],
            [60.0, 50.0],  # fine
        ],
        np.float32,
    )
    out = tr.track(a, pts, b)
    assert out.points.shape == (7, 2) and out.points.dtype == np.float32
    assert out.status.shape == (7,) and out.confidence.shape == (7,)
    assert (out.status[1:6] == TrackStatus.INVALID).all()
    assert (out.confidence[1:6] == 0).all()
    assert np.isfinite(out.points[[0, 6]]).all()
    assert ((out.confidence >= 0) & (out.confidence <= 1)).all()
    only_bad = tr.track(a, pts[1:4], b)
    assert (only_bad.status == TrackStatus.INVALID).all()
    assert len(tr.track(a, np.zeros((0, 2), np.float32), b)) == 0


@pytest.mark.parametrize("name", ["klt", "transformer"])
def test_bad_tracker_arguments_raise_tracker_input_error(trackers, images, name):
    tr = trackers[name]
    a = tr.prepare(images[0])
    for bad in (
        np.zeros((96, 128), np.float32),
        np.zeros((96, 128, 3), np.uint8),
        np.zeros((4, 4), np.uint8),
        "image.png",
    ):
        with pytest.raises(TrackerInputError):
            tr.prepare(bad)
    for pts in (np.zeros((5, 3)), np.zeros(7), [["a", "b"]]):
        with pytest.raises(TrackerInputError):
            tr.track(a, pts, a)
    with pytest.raises(TrackerInputError, match="mask"):
        tr.detect(a, 10, mask=np.ones((10, 10), np.uint8))
    assert len(tr.detect(a, 0)) == 0
    assert len(tr.detect(a, 10, mask=np.zeros((96, 128), np.uint8))) == 0
    assert issubclass(TrackerInputError, ValueError)
    with pytest.raises(TrackerInputError):
        create_tracker(name, no_such_option=1)
    with pytest.raises(TrackerInputError, match="unknown tracker"):
        create_tracker("superglue")


def test_a_bad_tracker_name_is_a_clean_error():
    with pytest.raises(ConfigError, match="tracker.name must be 'transformer' or 'klt'"):
        VOConfig().override(["tracker.name=sift"])
