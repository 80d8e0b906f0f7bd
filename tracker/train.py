"""Train the transformer tracker; export the shipped weights.

    python -m tracker.train --stage all --steps 3000 --out runs/train [--resume runs/train/last.pt]
    python -m tracker.train export runs/train/best.pt --out tracker/weights/tracker.pt
    python -m tracker.train export --init --out tracker/weights/tracker.pt   # untrained model
    python -m tracker.train eval tracker/weights/tracker.pt --pairs 96        # val metrics

    python -m tracker.train --preset gpu --out runs/gpu      # one H100, ~8 minutes

Curriculum (the paper's, then video; ``all`` runs the stages in order, split by STAGE_SHARES):
  primitives  synthetic primitives pairs, visible points only: soft-target CE + position loss
  occlusion   primitives with occluded points labelled OCL, their loss weight ramped 0 -> 1
  homography  real photos (coco_train + bsds_train) warped by random homographies, jitter
  video       homography pairs mixed with rendered video pairs 1..max_gap frames apart,
              whose OCL labels come from the depth test (true occlusion, not only the border)
  fine        the fine module alone (coarse frozen), L1 on the sub-pixel position, video mix
The XFeat backbone stays frozen (features under no_grad). Validation on bsds_val
homography pairs and rendered val video.
Under ``torchrun`` (WORLD_SIZE set) the same command trains with DDP; rank 0 logs and saves.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from tracker.backbone import XFeatBackbone
from tracker.checkpoint import load_checkpoint, load_state, save_checkpoint
from tracker.model import TransformerTracker

STAGES = ("primitives", "occlusion", "homography", "video", "fine")
#: Relative step shares; a plan normalises them over its stages (the four of the paper's
#: curriculum keep the v1 recipe's 0.1 / 0.1 / 0.55 / 0.25, ``video,fine`` splits 7 : 2).
STAGE_SHARES = {
    "primitives": 0.1,
    "occlusion": 0.1,
    "homography": 0.55,
    "video": 0.875,
    "fine": 0.25,
}


@dataclass
class TrainConfig:
    """Everything one training run needs (saved in each checkpoint)."""

    stage: str = "all"
    steps: int = 2000  # total optimizer steps (over all stages for ``all``)
    batch: int = 8
    lr: float = 2e-4  # AdamW learning rate (higher rates make the OCL decision oscillate)
    fine_lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup: int = 50
    height: int = 256
    width: int = 256
    points: int = 256
    pos_weight: float = 0.1  # coarse position loss (smooth L1, cell units)
    ocl_weight: float = 1.0  # final weight of the OCL cross-entropy
    max_gap: int | None = None  # rendered pairs: frames apart at most (None: PairConfig's)
    video_share: float = 0.5  # share of each video / fine batch from rendered video (0: none)
    rendered_cache: str | None = None  # folder of `python -m tracker.data cache`; None: render
    val_pairs: int = 48  # per validation set (homography, rendered video)
    val_size: tuple[int, int] = (256, 256)  # (H, W) of the validation pairs
    val_every: int = 200
    save_minutes: float = 3.0
    max_minutes: float | None = None  # wall-clock budget: save last.pt and stop when spent
    seed: int = 0
    threads: int = 1  # torch threads per process (more contend on a small shared CPU)
    workers: int = 0  # DataLoader workers (pair generation is cheap next to a training step)
    bf16: bool = False
    # TransformerTracker config overrides, on top of the config of the weights started from
    model: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Preset:
    """A named recipe: TrainConfig values, and where it runs and starts from."""

    config: dict  # TrainConfig fields (command-line options override them)
    needs_cuda: bool = False  # refuse to start (exit 2) without a CUDA GPU
    init_from_shipped: bool = False  # start from the shipped weights unless --init-from


PRESETS = {
    # the 2-core CPU: reduced resolution, rendered pairs from a cache written beforehand
    "cpu": Preset(
        {
            "stage": "video,fine",
            "steps": 10000,
            "height": 192,
            "width": 192,
            "rendered_cache": "runs/cache/rendered_192",
            "val_every": 500,
            "max_minutes": 150.0,
        },
        init_from_shipped=True,
    ),
    # one H100 in ~8 minutes: bf16, big batches, pairs rendered by data-loader workers
    "gpu": Preset(
        {
            "stage": "video,fine",
            "steps": 1500,
            "batch": 64,
            "lr": 4e-4,
            "workers": 14,
            "threads": 2,
            "bf16": True,
            "save_minutes": 1.0,
            "max_minutes": 7.5,
        },
        needs_cuda=True,
        init_from_shipped=True,
    ),
}


# --------------------------------------------------------------------------- losses


def soft_cell_targets(points2: torch.Tensor, h: int, w: int):
    """Bilinear weights over the 4 cells whose centres surround each true position.

    Returns indices (B, N, 4) into the h*w cells and weights (B, N, 4) summing to 1
    (cells outside the grid are dropped and the rest renormalised).
    """
    u = (points2[..., 0] - 3.5) / 8
    v = (points2[..., 1] - 3.5) / 8
    x0, y0 = torch.floor(u), torch.floor(v)
    fx, fy = u - x0, v - y0
    xs = torch.stack([x0, x0 + 1, x0, x0 + 1], -1)
    ys = torch.stack([y0, y0, y0 + 1, y0 + 1], -1)
    wts = torch.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], -1)
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    wts = wts * inside
    wts = wts / wts.sum(-1, keepdim=True).clamp_min(1e-6)
    idx = (ys.clamp(0, h - 1) * w + xs.clamp(0, w - 1)).long()
    return idx, wts


def coarse_losses(
    out: dict,
    points2: torch.Tensor,
    visible: torch.Tensor,
    h: int,
    w: int,
    ocl_weight: float,
    pos_weight: float,
) -> dict[str, torch.Tensor]:
    """Soft-target CE over the cells, CE on OCL for occluded points, position smooth-L1.

    The CE is a per-point mean with occluded points weighted by ``ocl_weight`` (a mean per
    group would give the few occluded points the weight of all visible ones).
    """
    log_prob = out["log_prob"]
    finite = torch.isfinite(points2).all(-1)
    vis = visible & finite
    idx, wts = soft_cell_targets(torch.nan_to_num(points2), h, w)
    ce_vis = -(log_prob.gather(-1, idx) * wts).sum(-1)
    ce_occ = -log_prob[..., -1]
    occ = ~visible
    nv, no = vis.sum().clamp_min(1), occ.sum()
    ce_sum, ocl_sum = (ce_vis * vis).sum(), (ce_occ * occ).sum()
    pos_err = F.smooth_l1_loss(out["coarse"] / 8, torch.nan_to_num(points2) / 8, reduction="none")
    pos = (pos_err.sum(-1) * vis).sum() / nv
    total = (ce_sum + ocl_weight * ocl_sum) / (nv + ocl_weight * no) + pos_weight * pos
    ce, ocl = ce_sum / nv, ocl_sum / no.clamp_min(1)
    return {"loss": total, "ce": ce.detach(), "ocl": ocl.detach(), "pos": pos.detach()}


def fine_loss(
    fine: torch.Tensor,
    coarse: torch.Tensor,
    points2: torch.Tensor,
    visible: torch.Tensor,
    radius: float,
) -> dict[str, torch.Tensor]:
    """Smooth-L1 (px) of the refined position, for visible points the window can reach."""
    gt = torch.nan_to_num(points2)
    reach = visible & ((coarse.detach() - gt).abs().max(-1).values < radius)
    err = F.smooth_l1_loss(fine, gt, reduction="none").sum(-1)
    loss = (err * reach).sum() / reach.sum().clamp_min(1)
    return {"loss": loss, "fine": loss.detach()}


# --------------------------------------------------------------------------- data


def make_dataset(
    kind: str,
    split: str,
    cfg: TrainConfig,
    include_occluded: bool,
    seed: int,
    num_samples: int | None = None,
):
    """The pair stream of one stage (tracker.data); tests replace this function."""
    from tracker.data import PairConfig, make_pair_dataset
    from tracker.data.cache import CachedPairs

    pc = PairConfig(
        height=cfg.height,
        width=cfg.width,
        num_points=cfg.points,
        include_occluded=include_occluded,
        num_samples=num_samples,
        **({"max_gap": cfg.max_gap} if cfg.max_gap else {}),
    )
    if kind == "rendered" and split == "train" and cfg.rendered_cache:
        return CachedPairs(cfg.rendered_cache, pc, seed=seed)
    return make_pair_dataset(kind, split, pc, seed=seed)


def stage_sources(stage: str, cfg: TrainConfig) -> list[tuple[str, bool, int]]:
    """(pair kind, with occluded points, samples per batch) of each data source of a stage."""
    if stage in ("video", "fine"):
        video = min(cfg.batch, max(0, round(cfg.batch * cfg.video_share)))
        mix = [("homography", True, cfg.batch - video), ("rendered", True, video)]
        return [m for m in mix if m[2] > 0]
    kind, occluded = {
        "primitives": ("primitives", False),
        "occlusion": ("primitives", True),
        "homography": ("homography", True),
    }[stage]
    return [(kind, occluded, cfg.batch)]


def batches(datasets: list, sizes: list[int], workers: int) -> Iterator[dict[str, torch.Tensor]]:
    """Endless batches; with several sources each batch concatenates ``sizes[i]`` of each."""
    share = max(1, workers // len(datasets)) if workers else 0
    loaders = [
        torch.utils.data.DataLoader(
            ds, batch_size=n, num_workers=share, persistent_workers=share > 0
        )
        for ds, n in zip(datasets, sizes, strict=True)
    ]

    def endless(loader):
        while True:
            yield from loader

    streams = [endless(loader) for loader in loaders]
    while True:
        parts = [next(s) for s in streams]
        yield {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


@torch.no_grad()
def backbone_maps(backbone: XFeatBackbone, images: torch.Tensor):
    out = backbone(images, with_fine=True)
    return out.feats, out.fine


# --------------------------------------------------------------------------- validation


@torch.no_grad()
def validate(
    model: TransformerTracker,
    val: list[dict],
    radius_px=(6.0, 3.0, 1.0),
    min_confidence: float = 0.0,
    ocl_threshold: float | None = None,
) -> dict:
    """Accuracy within 6/3/1 px of visible points (coarse and fine), OCL recall / false rate.

    A visible point counts as correct when it is not rejected as OCL and lies within the
    radius; accuracy = correct / visible points. ``prec6`` = correct / points predicted
    visible (the benchmark's accuracy); ``ocl_recall`` = occluded points rejected (OCL,
    or 3x3 mass below ``min_confidence`` when given, as `LearnedTracker` does);
    ``ocl_precision`` = rejected points that are truly occluded or out of view.
    """
    model.eval()
    sums: dict[str, float] = {}
    for item in val:
        out = model.forward_coarse(item["feats1"], item["points1"], item["feats2"])
        fine = model.refine(out, item["fine1"], item["points1"], item["fine2"])
        vis, occ = item["visible"], ~item["visible"]
        is_ocl = out["is_ocl"] if ocl_threshold is None else out["p_ocl"] >= ocl_threshold
        kept = ~is_ocl & (out["confidence"] >= min_confidence)
        gt = torch.nan_to_num(item["points2"])
        for name, pos in (("coarse", out["coarse"]), ("fine", fine)):
            err = (pos - gt).norm(dim=-1)
            for r in radius_px:
                key = f"{name}_acc{int(r)}"
                sums[key] = sums.get(key, 0.0) + float((vis & kept & (err < r)).sum())
            key = f"{name}_prec6"
            sums[key] = sums.get(key, 0.0) + float((vis & kept & (err < 6)).sum())
            med = f"{name}_err_sum"
            sums[med] = sums.get(med, 0.0) + float(err[vis & (err < 6)].sum())
            sums[f"{name}_n6"] = sums.get(f"{name}_n6", 0.0) + float((vis & (err < 6)).sum())
        sums["visible"] = sums.get("visible", 0.0) + float(vis.sum())
        sums["kept"] = sums.get("kept", 0.0) + float(kept.sum())
        sums["occluded"] = sums.get("occluded", 0.0) + float(occ.sum())
        sums["ocl_hit"] = sums.get("ocl_hit", 0.0) + float((occ & ~kept).sum())
        sums["ocl_false"] = sums.get("ocl_false", 0.0) + float((vis & ~kept).sum())
    res = {}
    nvis, nocc = max(sums["visible"], 1.0), max(sums["occluded"], 1.0)
    for name in ("coarse", "fine"):
        for r in radius_px:
            res[f"{name}_acc{int(r)}"] = sums[f"{name}_acc{int(r)}"] / nvis
        res[f"{name}_prec6"] = sums[f"{name}_prec6"] / max(sums["kept"], 1.0)
        res[f"{name}_mean_err6"] = sums[f"{name}_err_sum"] / max(sums[f"{name}_n6"], 1.0)
    res["ocl_recall"] = sums["ocl_hit"] / nocc
    res["ocl_false_rate"] = sums["ocl_false"] / nvis
    res["ocl_precision"] = sums["ocl_hit"] / max(sums["ocl_hit"] + sums["ocl_false"], 1.0)
    return res


#: The validation sets: metric-name prefix -> pair kind (val split, fixed seed).
VAL_SETS = {"": "homography", "video_": "rendered"}


@torch.no_grad()
def build_val(backbone: XFeatBackbone, cfg: TrainConfig, kind: str = "homography") -> list[dict]:
    """Fixed val pairs (bsds_val photos, or rendered val rooms) with backbone maps."""
    size = replace(cfg, height=cfg.val_size[0], width=cfg.val_size[1])
    ds = make_dataset(kind, "val", size, True, seed=12345, num_samples=cfg.val_pairs)
    device = next(backbone.parameters()).device
    items = []
    for batch in torch.utils.data.DataLoader(ds, batch_size=8, num_workers=0):
        batch = {k: v.to(device) for k, v in batch.items()}
        f1, fi1 = backbone_maps(backbone, batch["image1"])
        f2, fi2 = backbone_maps(backbone, batch["image2"])
        items.append(
            {
                "feats1": f1,
                "fine1": fi1,
                "feats2": f2,
                "fine2": fi2,
                "points1": batch["points1"],
                "points2": batch["points2"],
                "visible": batch["visible"],
            }
        )
    return items


# --------------------------------------------------------------------------- training


def lr_factor(step: int, total: int, warmup: int) -> float:
    """Linear warm-up, then cosine decay to 0.1 of the peak."""
    if step < warmup:
        return (step + 1) / warmup
    t = (step - warmup) / max(total - warmup, 1)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def set_trainable(model: TransformerTracker, stage: str) -> list[nn.Parameter]:
    fine = stage == "fine"
    for name, p in model.named_parameters():
        p.requires_grad_(name.startswith("fine.") == fine)
    return [p for p in model.parameters() if p.requires_grad]


#: The OCL logit must climb ~18 (cosine 0.9 / temperature 0.05) to compete with a match;
#: at lr 2e-4 Adam moves a scalar ~2e-4 per step, so the OCL bias and token learn faster.
FAST_LR = {"coarse.ocl_bias": 50.0, "ocl_token": 5.0}


def param_groups(model: nn.Module, params: list[nn.Parameter], lr: float) -> list[dict]:
    ids = {id(p) for p in params}
    groups, rest = [], []
    for name, p in model.named_parameters():
        if id(p) not in ids:
            continue
        if name in FAST_LR:
            groups.append(
                {
                    "params": [p],
                    "lr": lr * FAST_LR[name],
                    "base_lr": lr * FAST_LR[name],
                    "weight_decay": 0.0,
                }
            )
        else:
            rest.append(p)
    return [{"params": rest, "lr": lr, "base_lr": lr}, *groups]


def stage_names(stage: str) -> list[str]:
    """The stages of ``--stage``: one name, a comma list (in curriculum order) or ``all``."""
    names = list(STAGES) if stage == "all" else [n.strip() for n in stage.split(",")]
    bad = [n for n in names if n not in STAGES]
    if bad or not names:
        raise ValueError(f"unknown stage {bad or stage!r}; use all, or of {list(STAGES)}")
    return [n for n in STAGES if n in names]


def stage_plan(cfg: TrainConfig) -> list[tuple[str, int]]:
    """(stage, steps): the steps split by STAGE_SHARES over the stages of ``cfg.stage``."""
    names = stage_names(cfg.stage)
    total = sum(STAGE_SHARES[n] for n in names)
    ends, acc = [], 0.0
    for n in names:  # cumulative rounding: the stages' steps add up to cfg.steps
        acc += STAGE_SHARES[n] / total
        ends.append(int(round(cfg.steps * acc)))
    plan = [(n, e - b) for n, e, b in zip(names, ends, [0, *ends[:-1]], strict=True)]
    return [(n, k) for n, k in plan if k > 0]


class Logger:
    """CSV of training steps, CSV + JSON lines of validations (rank 0 only)."""

    def __init__(self, out: Path, enabled: bool) -> None:
        self.out, self.enabled = out, enabled
        self._train = self._val = None

    def _write(self, name: str, row: dict, attr: str) -> None:
        if not self.enabled:
            return
        f = getattr(self, attr)
        if f is None:
            path = self.out / name
            new = not path.exists()
            fh = open(path, "a", newline="")  # noqa: SIM115 (kept open for the run)
            f = (fh, csv.DictWriter(fh, fieldnames=list(row)), new)
            if new:
                f[1].writeheader()
            setattr(self, attr, f)
        f[1].writerow({k: row.get(k) for k in f[1].fieldnames})
        f[0].flush()

    def train(self, row: dict) -> None:
        self._write("train_log.csv", row, "_train")

    def val(self, row: dict) -> None:
        self._write("val_log.csv", row, "_val")
        if self.enabled:
            with open(self.out / "val_log.jsonl", "a") as fh:
                fh.write(json.dumps(row) + "\n")


def load_backbone(path: str | None) -> XFeatBackbone:
    """The backbone of a checkpoint that holds one (None: the shipped weights)."""
    from tracker.learned import shipped_weights

    path = path or str(shipped_weights())
    backbone = XFeatBackbone()
    load_state(backbone, load_checkpoint(path).get("backbone"), path, "backbone")
    return backbone.eval()


def train(
    cfg: TrainConfig,
    out: Path,
    resume: str | None = None,
    backbone_path: str | None = None,
    dataset_fn: Callable | None = None,
    init_from: str | None = None,
) -> dict:
    """Run the curriculum; returns the last validation metrics."""
    global make_dataset
    if dataset_fn is not None:
        make_dataset = dataset_fn
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    ddp = world > 1
    device = torch.device("cpu")
    if ddp:
        import torch.distributed as dist

        if torch.cuda.is_available():
            local = int(os.environ.get("LOCAL_RANK", "0"))
            torch.cuda.set_device(local)
            device = torch.device("cuda", local)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    elif torch.cuda.is_available():
        device = torch.device("cuda")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + rank)
    main = rank == 0
    out.mkdir(parents=True, exist_ok=True)
    log = Logger(out, main)

    plan = stage_plan(cfg)
    backbone = load_backbone(backbone_path).to(device)
    # the weights started from: a resumed run's, or --init-from's (weights only: a new
    # schedule); their architecture, with cfg.model's overrides on top
    source = resume or init_from
    blob = load_checkpoint(source) if source else {}
    model = TransformerTracker({**blob.get("config", {}).get("model", {}), **cfg.model})
    model = model.to(device)
    if source:
        load_state(model, blob["model"], source, "model")
    start_stage, start_step, global_step, best = 0, 0, 0, -1.0
    opt_state = None
    if resume:
        tr = blob.get("train", {})
        start_stage, start_step = tr.get("stage_index", 0), tr.get("stage_step", 0)
        global_step, best = tr.get("global_step", 0), tr.get("best", -1.0)
        opt_state = blob.get("optimizer")
    if main:
        (out / "config.json").write_text(json.dumps(asdict(cfg), indent=2))
    val = {}
    if main and cfg.val_pairs > 0:
        val = {prefix: build_val(backbone, cfg, kind) for prefix, kind in VAL_SETS.items()}

    metrics: dict = {}
    last_save = time.monotonic()
    t_start = time.monotonic()
    steps_done = 0

    def save(name: str, stage_index: int, stage_step: int, optimizer) -> None:
        if not main:
            return
        extra = {
            "train": {
                "stage_index": stage_index,
                "stage_step": stage_step,
                "global_step": global_step,
                "best": best,
                "stage": plan[min(stage_index, len(plan) - 1)][0],
            },
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
        }
        save_checkpoint(
            out / name,
            backbone=None,
            model=model,
            config={"model": model.conf, "train": asdict(cfg)},
            meta={"metrics": metrics, "global_step": global_step},
            extra=extra,
        )

    def run_val(stage: str) -> None:
        nonlocal metrics, best
        if not val:
            return
        metrics, score = {}, 0.0
        for prefix, items in val.items():
            m = validate(model, items)
            score += m["coarse_acc6"] + m["ocl_recall"] * 0.1
            metrics.update({prefix + k: v for k, v in m.items()})
        minutes = (time.monotonic() - t_start) / 60
        rate = steps_done / max(minutes * 60, 1e-9)
        metrics.update(step=global_step, stage=stage, minutes=minutes, steps_per_s=rate)
        log.val(metrics)
        if stage != "fine" and score > best:
            best = score
            save("best_coarse.pt", si, step, None)
        model.train()

    from tqdm import tqdm

    if global_step == 0:
        si, step = 0, 0
        run_val("init")
    for si, (stage, n_steps) in enumerate(plan):
        if si < start_stage:
            continue
        params = set_trainable(model, stage)
        lr = cfg.fine_lr if stage == "fine" else cfg.lr
        optimizer = torch.optim.AdamW(
            param_groups(model, params, lr), weight_decay=cfg.weight_decay
        )
        first = start_step if si == start_stage else 0
        if si == start_stage and opt_state is not None and first > 0:
            optimizer.load_state_dict(opt_state)
        net = model
        if ddp:
            net = nn.parallel.DistributedDataParallel(
                model, device_ids=[device.index] if device.type == "cuda" else None
            )
        sources = stage_sources(stage, cfg)
        datasets = []
        for k, (kind, occluded, _) in enumerate(sources):
            ds = make_dataset(kind, "train", cfg, occluded, seed=cfg.seed + 7919 * si + 31 * k)
            if hasattr(ds, "set_epoch"):
                ds.set_epoch(first)  # a resumed run draws fresh pairs
            datasets.append(ds)
        stream = batches(datasets, [n for *_, n in sources], cfg.workers)
        model.train()
        bar = tqdm(
            range(first, n_steps),
            desc=stage,
            disable=not main,
            dynamic_ncols=True,
            initial=first,
            total=n_steps,
            file=sys.stderr,
        )
        for step in bar:
            t0 = time.monotonic()
            batch = next(stream)
            for g in optimizer.param_groups:
                g["lr"] = g["base_lr"] * lr_factor(step, n_steps, min(cfg.warmup, n_steps // 5 + 1))
            img1, img2 = batch["image1"].to(device), batch["image2"].to(device)
            p1, p2 = batch["points1"].to(device), batch["points2"].to(device)
            visible = batch["visible"].to(device)
            f1, fi1 = backbone_maps(backbone, img1)
            f2, fi2 = backbone_maps(backbone, img2)
            h, w = f2.shape[-2:]
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                if stage == "fine":  # through net's forward, so DDP syncs the gradients
                    out_c = net(f1, p1, f2, fi1, fi2, coarse_frozen=True)
                    losses = fine_loss(
                        out_c["fine"].float(),
                        out_c["coarse"],
                        p2,
                        visible,
                        model.conf["fine_radius"],
                    )
                else:
                    out_c = net(f1, p1, f2)
                    ramp = min(1.0, step / max(n_steps * 0.5, 1)) if stage == "occlusion" else 1.0
                    ocl_w = 0.0 if stage == "primitives" else cfg.ocl_weight * ramp
                    out_c = {
                        k: (v.float() if v.is_floating_point() else v) for k, v in out_c.items()
                    }
                    losses = coarse_losses(out_c, p2, visible, h, w, ocl_w, cfg.pos_weight)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            optimizer.step()
            global_step += 1
            steps_done += 1
            row = {
                "step": global_step,
                "stage": stage,
                "stage_step": step + 1,
                "lr": optimizer.param_groups[0]["lr"],
                "step_s": time.monotonic() - t0,
                "minutes": (time.monotonic() - t_start) / 60,
            }
            row.update({k: float(v.detach()) for k, v in losses.items()})
            log.train(row)
            if main:
                bar.set_postfix(loss=f"{row['loss']:.3f}")
            if (step + 1) % cfg.val_every == 0:
                run_val(stage)
            if time.monotonic() - last_save > cfg.save_minutes * 60:
                save("last.pt", si, step + 1, optimizer)
                last_save = time.monotonic()
            if cfg.max_minutes and time.monotonic() - t_start > cfg.max_minutes * 60:
                save("last.pt", si, step + 1, optimizer)
                if main:
                    print(f"time limit of {cfg.max_minutes} min reached: {out / 'last.pt'}")
                return metrics
        bar.close()
        run_val(stage)
        save(f"stage_{si}_{stage}.pt", si + 1, 0, None)
        save("last.pt", si + 1, 0, None)
    if ddp:
        import torch.distributed as dist

        dist.destroy_process_group()
    return metrics


# --------------------------------------------------------------------------- export


def export(
    ckpt: str | None,
    out: Path,
    backbone_path: str | None,
    use_fine: str,
    model_conf: dict | None = None,
) -> Path:
    """Write the shipped fp16 checkpoint (backbone + model + config)."""
    backbone = load_backbone(backbone_path)
    meta: dict = {}
    if ckpt:
        blob = load_checkpoint(ckpt)
        model = TransformerTracker(blob["config"].get("model", {}))
        load_state(model, blob["model"], ckpt, "model")
        meta = dict(blob.get("meta", {}))
        meta["source_checkpoint"] = str(ckpt)
    else:
        model = TransformerTracker(model_conf or {})
        meta["source_checkpoint"] = "identity initialisation (untrained)"
    m = meta.get("metrics", {})
    if use_fine == "auto":
        fine = bool(m) and m.get("fine_acc1", 0.0) > m.get("coarse_acc1", 0.0)
    else:
        fine = use_fine == "yes"
    save_checkpoint(
        out,
        backbone=backbone,
        model=model,
        config={"model": model.conf, "use_fine": fine},
        meta=meta,
        half=True,
    )
    return out


def evaluate(
    ckpt: str,
    pairs: int,
    size: tuple[int, int],
    points: int,
    thresholds,
    ocl_thresholds=(None,),
    kind: str = "homography",
    max_gap: int | None = None,
) -> list:
    """Validation metrics of a checkpoint on bsds_val homography or rendered val pairs."""
    from tracker.learned import load_tracker_modules

    blob = load_checkpoint(ckpt)
    if blob.get("backbone") is not None:
        backbone, model, _ = load_tracker_modules(ckpt)
    else:
        backbone = load_backbone(None)
        model = TransformerTracker(blob["config"].get("model", {}))
        load_state(model, blob["model"], ckpt, "model")
    cfg = TrainConfig(points=points, val_pairs=pairs, val_size=tuple(size), max_gap=max_gap)
    val = build_val(backbone, cfg, kind)
    rows = []
    with torch.no_grad():
        for t in thresholds:
            for o in ocl_thresholds:
                m = validate(model.eval(), val, min_confidence=t, ocl_threshold=o)
                rows.append({"min_confidence": t, "ocl_threshold": o, **m})
    return rows


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "eval":
        p = argparse.ArgumentParser(prog="python -m tracker.train eval")
        p.add_argument("ckpt")
        p.add_argument("--pairs", type=int, default=96)
        p.add_argument("--size", type=int, nargs=2, default=(256, 256), metavar=("H", "W"))
        p.add_argument("--points", type=int, default=256)
        p.add_argument("--thresholds", type=float, nargs="+", default=[0.0])
        p.add_argument(
            "--ocl-thresholds",
            type=float,
            nargs="+",
            default=None,
            help="p(OCL) cut-offs to try besides the argmax rule",
        )
        p.add_argument("--kind", choices=("homography", "rendered"), default="homography")
        p.add_argument("--max-gap", type=int, default=None, help="rendered: frames apart")
        p.add_argument("--json", type=Path, default=None)
        a = p.parse_args(argv[1:])
        ocl = [None, *(a.ocl_thresholds or [])]
        rows = evaluate(
            a.ckpt, a.pairs, tuple(a.size), a.points, a.thresholds, ocl, a.kind, a.max_gap
        )
        for r in rows:
            print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}))
        if a.json:
            a.json.write_text(json.dumps(rows, indent=2))
        return
    if argv and argv[0] == "export":
        p = argparse.ArgumentParser(prog="python -m tracker.train export")
        p.add_argument("ckpt", nargs="?", help="training checkpoint (omit with --init)")
        p.add_argument("--init", action="store_true", help="export the untrained model")
        p.add_argument("--out", type=Path, default=Path("tracker/weights/tracker.pt"))
        p.add_argument("--backbone", default=None, help="checkpoint holding backbone weights")
        p.add_argument("--use-fine", choices=("auto", "yes", "no"), default="auto")
        a = p.parse_args(argv[1:])
        if not a.init and not a.ckpt:
            p.error("give a checkpoint or --init")
        path = export(None if a.init else a.ckpt, a.out, a.backbone, a.use_fine)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
        return
    p = argparse.ArgumentParser(prog="python -m tracker.train", description=__doc__.split("\n")[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default=None, help="a recipe's defaults")
    p.add_argument("--stage", default=None, help="all, a stage, or a comma list of stages")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--resume", default=None, help="continue a run where its checkpoint stopped")
    p.add_argument("--init-from", default=None, help="start a new schedule from these weights")
    p.add_argument("--batch", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--fine-lr", type=float, default=None, help="the fine stage's rate")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--size", type=int, nargs=2, default=None, metavar=("H", "W"))
    p.add_argument("--points", type=int, default=None)
    p.add_argument("--max-gap", type=int, default=None, help="rendered pairs: frames apart")
    p.add_argument("--video-share", type=float, default=None, help="rendered share of a batch")
    p.add_argument("--rendered-cache", default=None, help="folder from `tracker.data cache`")
    p.add_argument("--val-every", type=int, default=None)
    p.add_argument("--val-pairs", type=int, default=None)
    p.add_argument("--save-minutes", type=float, default=None)
    p.add_argument("--max-minutes", type=float, default=None, help="stop (resumable) after")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--bf16", action="store_true", default=None)
    p.add_argument("--backbone", default=None, help="checkpoint holding backbone weights")
    p.add_argument("--model", type=json.loads, default=None, help='JSON, e.g. {"num_layers": 2}')
    a = p.parse_args(argv)
    given = {
        "stage": a.stage,
        "steps": a.steps,
        "batch": a.batch,
        "lr": a.lr,
        "fine_lr": a.fine_lr,
        "threads": a.threads,
        "workers": a.workers,
        "height": a.size[0] if a.size else None,
        "width": a.size[1] if a.size else None,
        "points": a.points,
        "max_gap": a.max_gap,
        "video_share": a.video_share,
        "rendered_cache": a.rendered_cache,
        "val_every": a.val_every,
        "val_pairs": a.val_pairs,
        "save_minutes": a.save_minutes,
        "max_minutes": a.max_minutes,
        "seed": a.seed,
        "bf16": a.bf16,
        "model": a.model,
    }
    preset = PRESETS.get(a.preset, Preset({}))
    cfg = TrainConfig(**{**preset.config, **{k: v for k, v in given.items() if v is not None}})
    if preset.needs_cuda and not torch.cuda.is_available():
        print(f"error: --preset {a.preset} needs a CUDA GPU and this machine has none.")
        sys.exit(2)
    init_from = a.init_from
    if init_from is None and preset.init_from_shipped and not a.resume:
        from tracker.learned import shipped_weights

        init_from = str(shipped_weights())
    try:
        stage_plan(cfg)
        metrics = train(cfg, a.out, a.resume, a.backbone, init_from=init_from)
    except ValueError as exc:
        p.error(str(exc))
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
