"""Training loop end to end on a tiny stand-in dataset; resume; export."""

import json

import numpy as np
import pytest
import torch
from torch.utils.data import IterableDataset

from tracker.checkpoint import load_checkpoint
from tracker.learned import LearnedTracker
from tracker.train import (
    PRESETS,
    TrainConfig,
    export,
    lr_factor,
    main,
    stage_plan,
    stage_sources,
    train,
)


class ShiftPairs(IterableDataset):
    """Stand-in for tracker.data: a smooth random image and the same image shifted."""

    def __init__(self, cfg: TrainConfig, occluded: bool, seed: int, num_samples=None):
        self.cfg, self.occluded, self.seed, self.n = cfg, occluded, seed, num_samples

    def __iter__(self):
        rng = np.random.default_rng(self.seed)
        h, w, n = self.cfg.height, self.cfg.width, self.cfg.points
        i = 0
        while self.n is None or i < self.n:
            base = torch.nn.functional.interpolate(
                torch.from_numpy(rng.random((1, 1, h // 4 + 4, w // 4 + 4), np.float32)),
                scale_factor=4,
                mode="bilinear",
            )[0]
            dx, dy = (int(v) for v in rng.integers(-6, 7, 2))
            img1 = base[:, 8 : 8 + h, 8 : 8 + w]
            img2 = base[:, 8 - dy : 8 - dy + h, 8 - dx : 8 - dx + w]
            p1 = torch.from_numpy(rng.uniform(4, [w - 5, h - 5], (n, 2)).astype(np.float32))
            p2 = p1 + torch.tensor([dx, dy], dtype=torch.float32)
            visible = torch.ones(n, dtype=torch.bool)
            if self.occluded:
                visible[: n // 5] = False
            yield {"image1": img1, "image2": img2, "points1": p1, "points2": p2, "visible": visible}
            i += 1


def stand_in(kind, split, cfg, include_occluded, seed, num_samples=None):
    return ShiftPairs(cfg, include_occluded, seed, num_samples)


def small_config(**kw):
    base = dict(
        stage="all",
        steps=10,
        batch=2,
        height=64,
        width=64,
        points=16,
        val_pairs=2,
        val_every=4,
        save_minutes=0.0,
        model={"d_model": 32, "num_heads": 2, "num_layers": 1},
    )
    base.update(kw)
    return TrainConfig(**base)


def test_stage_plan_and_schedule():
    plan = stage_plan(TrainConfig(stage="all", steps=100))
    assert [s for s, _ in plan] == ["primitives", "occlusion", "homography", "video", "fine"]
    assert sum(n for _, n in plan) == 100
    # the paper's four stages keep the v1 recipe's split (2400 steps: 240 / 240 / 1320 / 600)
    v1 = stage_plan(TrainConfig(stage="primitives,occlusion,homography,fine", steps=2400))
    assert [n for _, n in v1] == [240, 240, 1320, 600]
    assert stage_plan(TrainConfig(stage="fine", steps=7)) == [("fine", 7)]
    # a comma list runs in curriculum order, the steps split by the stages' shares
    assert stage_plan(TrainConfig(stage="fine,video", steps=90)) == [("video", 70), ("fine", 20)]
    with pytest.raises(ValueError, match="unknown stage"):
        stage_plan(TrainConfig(stage="video,finer"))
    assert lr_factor(0, 100, 10) < lr_factor(9, 100, 10) == 1.0
    assert abs(lr_factor(100, 100, 10) - 0.1) < 1e-9


def test_train_resume_export(tmp_path):
    cfg = small_config(steps=20)
    assert [n for _, n in stage_plan(cfg)] == [1, 1, 6, 9, 3]
    metrics = train(cfg, tmp_path / "run", dataset_fn=stand_in)
    for name in ("train_log.csv", "val_log.csv", "val_log.jsonl", "last.pt", "config.json"):
        assert (tmp_path / "run" / name).is_file()
    assert {"coarse_acc6", "fine_acc1", "ocl_recall"} <= set(metrics)
    rows = (tmp_path / "run" / "train_log.csv").read_text().splitlines()
    assert len(rows) == 1 + 20
    vals = [json.loads(x) for x in (tmp_path / "run" / "val_log.jsonl").read_text().splitlines()]
    assert vals[0]["stage"] == "init" and vals[-1]["step"] == 20

    blob = load_checkpoint(tmp_path / "run" / "last.pt")
    assert blob["train"]["global_step"] == 20
    # resume after stage 2 (occlusion) with a longer plan: homography, video, fine run again
    mid = tmp_path / "run" / "stage_1_occlusion.pt"
    assert load_checkpoint(mid)["train"]["global_step"] == 2
    longer = small_config(steps=24)
    train(longer, tmp_path / "run", resume=str(mid), dataset_fn=stand_in)
    rest = sum(n for _, n in stage_plan(longer)[2:])
    assert load_checkpoint(tmp_path / "run" / "last.pt")["train"]["global_step"] == 2 + rest

    # a new schedule from finished weights (--init-from)
    train(
        small_config(stage="fine", steps=2),
        tmp_path / "run2",
        init_from=str(tmp_path / "run" / "last.pt"),
        dataset_fn=stand_in,
    )
    assert load_checkpoint(tmp_path / "run2" / "last.pt")["train"]["global_step"] == 2
    # the weights started from keep their architecture (d_model 32) unless cfg.model says
    train(
        small_config(stage="fine", steps=1, model={"temperature": 0.07}),
        tmp_path / "run3",
        init_from=str(tmp_path / "run" / "last.pt"),
        dataset_fn=stand_in,
    )
    conf = load_checkpoint(tmp_path / "run3" / "last.pt")["config"]["model"]
    assert conf["d_model"] == 32 and conf["num_layers"] == 1 and conf["temperature"] == 0.07

    out = export(str(tmp_path / "run" / "last.pt"), tmp_path / "ship.pt", None, "auto")
    shipped = load_checkpoint(out)
    assert shipped["model"]["coarse.log_temperature"].dtype == torch.float16
    trk = LearnedTracker(weights=str(out))
    img = (np.random.default_rng(0).random((64, 80)) * 255).astype(np.uint8)
    f = trk.prepare(img)
    assert trk.track(f, np.array([[30.0, 30.0]], np.float32), f).points.shape == (1, 2)


def test_export_init_cli(tmp_path, capsys):
    main(["export", "--init", "--out", str(tmp_path / "init.pt")])
    assert "wrote" in capsys.readouterr().out
    blob = load_checkpoint(tmp_path / "init.pt")
    assert blob["config"]["use_fine"] is False
    assert blob["meta"]["source_checkpoint"].startswith("identity")


def test_video_stage_mixes_homography_and_rendered_pairs(tmp_path):
    made = []

    def recording(kind, split, cfg, include_occluded, seed, num_samples=None):
        made.append((kind, split))
        return stand_in(kind, split, cfg, include_occluded, seed, num_samples)

    cfg = small_config(stage="video", steps=2, batch=4, video_share=0.25)
    assert stage_sources("video", cfg) == [("homography", True, 3), ("rendered", True, 1)]
    assert stage_sources("homography", cfg) == [("homography", True, 4)]
    metrics = train(cfg, tmp_path / "run", dataset_fn=recording)
    assert ("homography", "train") in made and ("rendered", "train") in made
    assert ("rendered", "val") in made  # validated on rendered video as well
    assert {"ocl_precision", "video_ocl_precision", "video_coarse_acc6"} <= set(metrics)
    assert metrics["steps_per_s"] > 0


def test_gpu_preset_refuses_without_cuda(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exc:
        main(["--preset", "gpu", "--out", str(tmp_path / "gpu")])
    assert exc.value.code == 2
    out = capsys.readouterr().out.strip()
    assert "CUDA" in out and len(out.splitlines()) == 1
    assert not (tmp_path / "gpu").exists()


def test_gpu_preset_recipe_runs_tiny_on_cpu(tmp_path):
    """The preset's own recipe (bf16, workers, video + fine), only shrunk to CPU size."""
    recipe = dict(PRESETS["gpu"].config)
    assert recipe["bf16"] and recipe["workers"] > 0 and PRESETS["gpu"].needs_cuda
    tiny = dict(steps=4, batch=4, workers=2, height=64, width=64, points=16, val_pairs=2)
    tiny.update(
        val_every=2, val_size=(64, 64), model={"d_model": 32, "num_heads": 2, "num_layers": 1}
    )
    metrics = train(TrainConfig(**{**recipe, **tiny}), tmp_path / "run", dataset_fn=stand_in)
    assert np.isfinite(metrics["coarse_acc6"]) and metrics["stage"] == "fine"
    assert load_checkpoint(tmp_path / "run" / "last.pt")["train"]["global_step"] == 4


def test_learning_rates_reach_the_run_config(tmp_path, monkeypatch):
    import tracker.train as tt

    seen = {}
    monkeypatch.setattr(tt, "train", lambda cfg, *a, **k: seen.setdefault("cfg", cfg) and {})
    main(
        ["--stage", "homography,fine", "--lr", "5e-5", "--fine-lr", "2.5e-4"]
        + ["--out", str(tmp_path / "run")]
    )
    assert seen["cfg"].lr == 5e-5 and seen["cfg"].fine_lr == 2.5e-4
