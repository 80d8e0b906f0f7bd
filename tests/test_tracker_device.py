"""LearnedConfig.device / precision and vo-front --device, on the CPU (the selection logic
with a mocked torch.cuda / MPS, the GPU autocast code path run as CPU autocast)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from tracker import runtime
from tracker.base import TrackStatus
from tracker.errors import TrackerInputError
from tracker.learned import LearnedTracker
from tracker.runtime import autocast_dtype, select_device
from vo_front import cli


def _gpus(monkeypatch, cuda: bool, mps: bool) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(runtime, "mps_available", lambda: mps)


@pytest.mark.parametrize(
    "cuda, mps, picked", [(True, True, "cuda"), (False, True, "mps"), (False, False, "cpu")]
)
def test_auto_picks_cuda_then_mps_then_the_cpu(monkeypatch, cuda, mps, picked):
    _gpus(monkeypatch, cuda, mps)
    assert select_device("auto").type == picked
    assert select_device("cpu").type == "cpu"


def test_a_named_missing_gpu_is_an_error_not_a_fallback(monkeypatch):
    _gpus(monkeypatch, cuda=False, mps=False)
    with pytest.raises(TrackerInputError, match="device cuda: CUDA is not available"):
        select_device("cuda")
    with pytest.raises(TrackerInputError, match="device mps"):
        select_device("mps")
    with pytest.raises(TrackerInputError, match="use one of auto, cpu, cuda, mps"):
        select_device("tpu")
    with pytest.raises(TrackerInputError, match="device cuda"):
        LearnedTracker(device="cuda")


def test_precision_applies_on_a_gpu_only():
    assert autocast_dtype("bf16", torch.device("cuda")) is torch.bfloat16
    assert autocast_dtype("fp16", torch.device("mps")) is torch.float16
    assert autocast_dtype("fp32", torch.device("cuda")) is None
    assert autocast_dtype("bf16", torch.device("cpu")) is None
    with pytest.raises(TrackerInputError, match="precision 'int8'"):
        autocast_dtype("int8", torch.device("cuda"))


def _pair(seed=3):
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.random((16, 20)).astype(np.float32), (160, 128), cv2.INTER_CUBIC)
    img = ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)
    img2 = cv2.warpAffine(img, np.float32([[1, 0, 4.0], [0, 1, -2.0]]), (160, 128))
    ys, xs = np.mgrid[24:104:10, 24:136:10]
    return img, img2, np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32)


def test_the_tensors_live_on_the_tracker_device_and_outputs_match():
    img, img2, pts = _pair()
    auto, cpu = LearnedTracker(device="auto"), LearnedTracker(device="cpu")
    assert auto.device == select_device("auto") and cpu.device.type == "cpu"
    f = cpu.prepare(img)
    assert f.feats.device == cpu.device and next(cpu.model.parameters()).device == cpu.device
    a = auto.track(auto.prepare(img), pts, auto.prepare(img2))
    b = cpu.track(f, pts, cpu.prepare(img2))
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.points, b.points)


def test_the_autocast_path_returns_float32_and_keeps_the_matches(monkeypatch):
    """The GPU's autocast code path, run as bf16 CPU autocast: float32 outputs, the same
    decisions for nearly every point and positions within a fraction of a cell."""
    img, img2, pts = _pair()
    ref = LearnedTracker(device="cpu")
    monkeypatch.setattr("tracker.learned.autocast_dtype", lambda p, d: torch.bfloat16)
    half = LearnedTracker(device="cpu", precision="bf16")
    assert half._autocast is torch.bfloat16
    f1, f2 = half.prepare(img), half.prepare(img2)
    assert f1.feats.dtype == torch.float32 and f1.fine.dtype == torch.float32
    a, b = ref.track(ref.prepare(img), pts, ref.prepare(img2)), half.track(f1, pts, f2)
    assert b.points.dtype == np.float32
    both = (a.status == TrackStatus.TRACKED) & (b.status == TrackStatus.TRACKED)
    assert both.mean() > 0.8 and (a.status == b.status).mean() > 0.9
    assert np.median(np.linalg.norm(a.points[both] - b.points[both], axis=1)) < 1.0


def test_cli_device_cuda_without_cuda_is_one_line_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    out = tmp_path / "o"
    assert cli.main(["--device", "cuda", "--out", str(out), "--synthetic-frames", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vo-front: error: device cuda: CUDA is not")
    assert not out.exists()  # failed before rendering or touching --out


def test_cli_device_sets_the_tracker_setting():
    args = cli.build_parser().parse_args(["--device", "cpu", "--set", "tracker.name=klt"])
    config = cli.resolve_config(args)
    assert config.tracker.transformer.device == "cpu" and config.tracker.name == "klt"
    assert cli.resolve_config(cli.build_parser().parse_args([])).tracker.transformer.device == (
        "auto"
    )
