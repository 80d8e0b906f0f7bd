"""Checkpoint round trip and the errors for bad files."""

import pytest
import torch

from tracker.backbone import XFeatBackbone
from tracker.checkpoint import load_checkpoint, load_state, save_checkpoint
from tracker.errors import CheckpointError
from tracker.learned import LearnedTracker, load_tracker_modules
from tracker.model import TransformerTracker


def _models():
    torch.manual_seed(0)
    model = TransformerTracker({"num_layers": 1})
    for p in model.parameters():  # leave identity init so the check is meaningful
        p.data.add_(torch.randn_like(p) * 0.05)
    return XFeatBackbone().eval(), model.eval()


def test_round_trip_gives_equal_outputs(tmp_path):
    backbone, model = _models()
    path = save_checkpoint(tmp_path / "t.pt", backbone, model, config={"model": model.conf})
    b2, m2, blob = load_tracker_modules(path)
    f1, f2 = torch.randn(1, 64, 3, 4), torch.randn(1, 64, 3, 4)
    pts = torch.rand(1, 6, 2) * 20
    img = torch.rand(1, 1, 32, 40)
    with torch.no_grad():
        assert torch.equal(model(f1, pts, f2)["log_prob"], m2(f1, pts, f2)["log_prob"])
        assert torch.equal(backbone(img).feats, b2(img).feats)
    assert blob["config"]["model"]["num_layers"] == 1


def test_half_checkpoint_is_close(tmp_path):
    backbone, model = _models()
    path = save_checkpoint(tmp_path / "h.pt", backbone, model, {"model": model.conf}, half=True)
    _, m2, _ = load_tracker_modules(path)
    f1, f2 = torch.randn(1, 64, 3, 4), torch.randn(1, 64, 3, 4)
    pts = torch.rand(1, 6, 2) * 20
    with torch.no_grad():
        a, b = model(f1, pts, f2)["log_prob"].exp(), m2(f1, pts, f2)["log_prob"].exp()
    assert (a - b).abs().max() < 0.02


def test_missing_truncated_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    backbone, model = _models()
    good = save_checkpoint(tmp_path / "g.pt", backbone, model, {"model": model.conf})
    data = good.read_bytes()
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated.pt"):
        load_checkpoint(bad)
    foreign = tmp_path / "foreign.pt"
    torch.save(model.state_dict(), foreign)
    with pytest.raises(CheckpointError, match="not a vo_front tracker checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="truncated.pt"):
        LearnedTracker(weights=str(bad))


def test_wrong_architecture(tmp_path):
    backbone, model = _models()
    path = save_checkpoint(tmp_path / "w.pt", backbone, model, {"model": {"num_layers": 3}})
    with pytest.raises(CheckpointError, match="w.pt.*do not fit"):
        load_tracker_modules(path)
    blob = load_checkpoint(path)
    with pytest.raises(CheckpointError, match="model weights do not fit"):
        load_state(
            TransformerTracker({"d_model": 32, "num_heads": 2}), blob["model"], path, "model"
        )
    no_model = save_checkpoint(tmp_path / "b.pt", backbone, None)
    with pytest.raises(CheckpointError, match="holds no model weights"):
        load_tracker_modules(no_model)
