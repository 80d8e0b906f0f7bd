"""LearnedTracker: the `Tracker` built on the XFeat backbone + `TransformerTracker`."""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from tracker.backbone import XFeatBackbone, fused_for_inference, keypoint_heatmap
from tracker.base import (
    Detections,
    Tracker,
    TrackOutput,
    TrackStatus,
    check_image,
    check_mask,
    check_points,
    check_prediction,
    inside_image,
    select_spread,
    with_overrides,
)
from tracker.checkpoint import load_checkpoint, load_state
from tracker.denoise import denoise
from tracker.errors import CheckpointError, TrackerError, TrackerInputError
from tracker.model import TransformerTracker, sample_map
from tracker.refine import PatchCache, RefineConfig, affine_match_score, refine_positions
from tracker.runtime import autocast, autocast_dtype, select_device

# a guess counts as another candidate only this far (px) from the tracked position
GUESS_MIN_PX = 1.0


def shipped_weights() -> Path:
    """The checkpoint shipped inside the package (``tracker/weights/tracker.pt``)."""
    return Path(str(importlib.resources.files("tracker").joinpath("weights", "tracker.pt")))


@dataclass
class LearnedConfig:
    """Settings of the learned tracker; the defaults work."""

    weights: str | None = None  # checkpoint path; None = the shipped tracker/weights/tracker.pt
    min_confidence: float = 0.1  # 3x3 probability mass below this -> LOW_CONFIDENCE
    use_fine: bool | None = None  # sub-pixel fine stage; None = as the checkpoint recommends
    # photometric Lucas-Kanade polish of each tracked position (tracker.refine); it moves a
    # point at most refine.max_shift px, so the learned cell / OCL decision stands
    photometric_refine: bool = True
    refine: RefineConfig = field(default_factory=RefineConfig)  # the polish's settings
    # forward-backward check: track the predictions back to image 1 (coarse stage only) and
    # reject points that return farther than fb_threshold px. Off: in the front-end the
    # geometry catches the same tracks for less time (docs/design_decisions.md)
    fb_check: bool = False
    fb_threshold: float = 12.0  # px a point may miss its start by on the way back
    # torch CPU threads (process-wide); 1 is robust on a shared CPU. None = torch's setting
    num_threads: int | None = 1
    device: str = "auto"  # where the network runs: auto (CUDA, then MPS, then CPU), cpu, cuda, mps
    # autocast of the backbone and attention stack on a GPU: fp32 (off) | bf16 | fp16; the
    # matching, the fine regression and the polish stay float32, and the CPU always runs fp32
    precision: str = "fp32"
    # torch.compile the attention stack (inductor; needs a C++ compiler, compiles on load)
    compile: bool = False
    # frames whose estimated noise std exceeds denoise_threshold grey levels (None = never)
    # are blurred by denoise_sigma px before the backbone (tracker.denoise)
    denoise_threshold: float | None = 2.0
    denoise_sigma: float = 0.6  # Gaussian blur sigma (px) of a noisy frame
    # with a motion prior (track(..., predicted=)), a point's coarse match is searched only
    # among the cells within search_radius px of its predicted position (the OCL token
    # competes as always), so it cannot jump to a look-alike across the image
    search_radius: float = 32.0
    detection_threshold: float = 0.05  # keypoint heatmap threshold (XFeat's default)
    nms_size: int = 5  # NMS window of the keypoint heatmap (px)


@dataclass
class LearnedFeatures:
    """Per-frame backbone output (batch of one) and the image it came from (after
    `tracker.denoise`: the photometric polish works on that image too)."""

    image: np.ndarray
    shape: tuple[int, int]
    feats: torch.Tensor  # (1, 64, ceil(H/8), ceil(W/8))
    feats_unit: torch.Tensor  # feats normalised to unit length per cell (once per frame)
    keypoint_logits: torch.Tensor  # (1, 65, ceil(H/8), ceil(W/8))
    reliability: torch.Tensor  # (1, 1, ceil(H/8), ceil(W/8))
    fine: torch.Tensor  # (1, 24, ceil(H/4), ceil(W/4))
    fine_map: torch.Tensor | None = None  # the model's fine descriptor map, made on first use
    tokens: torch.Tensor | None = None  # the model's image-2 tokens, made on first use
    # the photometric polish's patches of this image, kept while it is image 1 (an anchor)
    patches: PatchCache = field(default_factory=PatchCache, repr=False)


def load_tracker_modules(
    path: str | Path,
) -> tuple[XFeatBackbone, TransformerTracker, dict]:
    """Backbone + model from one of our checkpoints, in eval mode (CheckpointError if unfit)."""
    blob = load_checkpoint(path)
    config = blob.get("config", {})
    try:
        model = TransformerTracker(config.get("model", {}))
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path}: bad model config ({exc})") from None
    backbone = XFeatBackbone()
    load_state(backbone, blob.get("backbone"), path, "backbone")
    load_state(model, blob.get("model"), path, "model")
    return backbone.eval(), model.eval(), blob


class LearnedTracker(Tracker):
    """The transformer keypoint tracker behind the common `Tracker` interface."""

    name = "transformer"
    border_fallback = True  # MODEL_CARD.md, "Where it is weakest"

    def __init__(self, config: LearnedConfig | None = None, **overrides) -> None:
        config = with_overrides(config or LearnedConfig(), overrides)
        if isinstance(config.refine, dict):  # e.g. from JSON tracker options
            try:
                config.refine = RefineConfig(**config.refine)
            except TypeError as exc:
                raise TrackerInputError(f"LearnedConfig.refine: {exc}") from None
        self.config = config
        self.device = select_device(config.device)
        self._autocast = autocast_dtype(config.precision, self.device)
        if config.num_threads:
            torch.set_num_threads(int(config.num_threads))
        self.weights = Path(config.weights) if config.weights else shipped_weights()
        backbone, model, blob = load_tracker_modules(self.weights)
        self.model = model.to(self.device)
        # BatchNorms folded: inference only
        self.backbone = fused_for_inference(backbone).to(self.device)
        recommended = bool(blob.get("config", {}).get("use_fine", False))
        self.use_fine = recommended if config.use_fine is None else bool(config.use_fine)
        self.meta = blob.get("meta", {})
        if config.compile:
            self._compile_attention()

    def _compile_attention(self) -> None:
        """`torch.compile` the attention stack, warmed up on small inputs of three sizes so
        that compilation (and its failures) happen here and the query count stays dynamic."""
        stack = torch.compile(self.model.attention, dynamic=True)
        d, dev = self.model.conf["d_model"], self.device
        try:
            with torch.inference_mode(), autocast(dev, self._autocast):
                for n, m in ((5, 17), (7, 33), (9, 65)):
                    stack(torch.zeros(1, n, d, device=dev), torch.zeros(1, m, d, device=dev))
        except Exception as exc:  # inductor / C++ compiler failures have many types
            raise TrackerError(f"LearnedConfig.compile: torch.compile failed ({exc})") from None
        self.model.attention = stack

    # ----------------------------------------------------------------- per frame
    @torch.inference_mode()
    def prepare(self, image: np.ndarray) -> LearnedFeatures:
        cfg = self.config
        image = denoise(check_image(image), cfg.denoise_threshold, cfg.denoise_sigma)
        x = torch.from_numpy(image).to(self.device).float().div_(255.0)[None, None]
        with autocast(self.device, self._autocast):
            out = self.backbone(x, with_fine=True)
        feats = out.feats.float()
        f = LearnedFeatures(
            image=image,
            shape=(int(image.shape[0]), int(image.shape[1])),
            feats=feats,
            feats_unit=F.normalize(feats, dim=1),
            keypoint_logits=out.keypoint_logits.float(),
            reliability=out.reliability.float(),
            fine=out.fine.float(),
        )
        # what the frame needs as image 2, made here so that a pipelined front-end makes it
        # in its worker thread (Frontend.prefetch) while the previous frame is tracked
        self._tokens(f)
        if self.use_fine:
            self._fine_map(f)
        return f

    @staticmethod
    def _check_features(f: LearnedFeatures, argument: str) -> None:
        if not isinstance(f, LearnedFeatures):
            raise TrackerInputError(
                f"{argument}: expected LearnedFeatures from LearnedTracker.prepare, "
                f"got {type(f).__name__}"
            )
        h, w = f.shape
        cells = (-(-h // 8), -(-w // 8))
        if tuple(f.image.shape[:2]) != (h, w) or tuple(f.feats.shape[-2:]) != cells:
            raise TrackerInputError(
                f"{argument}: image {tuple(f.image.shape)} / shape {f.shape} do not match its "
                f"features {tuple(f.feats.shape[-2:])} cells; call prepare() on the image again"
            )

    # ----------------------------------------------------------------- tracking
    def _fine_map(self, f: LearnedFeatures) -> torch.Tensor:
        if f.fine_map is None:  # cached: a video frame is image 2, then image 1
            f.fine_map = self.model.fine.fine_map(f.fine, f.feats_unit)
        return f.fine_map

    def _tokens(self, f: LearnedFeatures) -> torch.Tensor:
        if f.tokens is None:  # cached: every call into this frame (anchored, chained, FB)
            with autocast(self.device, self._autocast):
                f.tokens = self.model.image_tokens(f.feats_unit)
        return f.tokens

    @torch.inference_mode()
    def _run(
        self,
        a: LearnedFeatures,
        pts: np.ndarray,
        b: LearnedFeatures,
        fine: bool = True,
        predicted: np.ndarray | None = None,
    ):
        dev = self.device
        p = torch.from_numpy(pts).to(dev)[None]
        search = None
        if predicted is not None:
            search = (torch.from_numpy(predicted).to(dev)[None], float(self.config.search_radius))
        tokens = self._tokens(b)
        with autocast(dev, self._autocast):
            out = self.model.match_coarse(
                a.feats_unit, p, b.feats_unit, tokens2=tokens, search=search
            )
        pos = out["coarse"]
        if fine and self.use_fine:
            maps = (self._fine_map(a), self._fine_map(b))
            pos = self.model.refine(out, a.fine, p, b.fine, maps=maps)
        return (
            pos[0].cpu().numpy().astype(np.float32),
            out["confidence"][0].cpu().numpy().astype(np.float32),
            out["is_ocl"][0].cpu().numpy(),
        )

    def track(
        self,
        prev: LearnedFeatures,
        points: np.ndarray,
        cur: LearnedFeatures,
        predicted: np.ndarray | None = None,
        guesses: np.ndarray | None = None,
    ) -> TrackOutput:
        self._check_features(prev, "prev")
        self._check_features(cur, "cur")
        pts = check_points(points)
        n = len(pts)
        if n == 0:
            return TrackOutput.empty()
        predicted = check_prediction(predicted, n)
        guesses = check_prediction(guesses, n, "guesses")
        out_pts = np.full((n, 2), np.nan, np.float32)
        status = np.full(n, TrackStatus.INVALID, np.uint8)
        confidence = np.zeros(n, np.float32)
        valid = inside_image(pts, prev.shape)
        idx = np.flatnonzero(valid)
        if len(idx) == 0:
            return TrackOutput(out_pts, status, confidence)
        prior = None if predicted is None else predicted[idx]
        pos, conf, is_ocl = self._run(prev, pts[idx], cur, predicted=prior)
        st = np.full(len(idx), TrackStatus.TRACKED, np.uint8)
        st[conf < self.config.min_confidence] = TrackStatus.LOW_CONFIDENCE
        st[~inside_image(pos, cur.shape)] = TrackStatus.OCCLUDED
        st[is_ocl] = TrackStatus.OCCLUDED
        if self.config.photometric_refine:
            ok = np.flatnonzero(st == TrackStatus.TRACKED)
            pos[ok], _ = refine_positions(
                prev.image, pts[idx[ok]], cur.image, pos[ok], self.config.refine, prev.patches
            )
        if self.config.fb_check:
            ok = np.flatnonzero(st == TrackStatus.TRACKED)
            if len(ok):
                # The return trip's OCL decision is not used: it also rejected points
                # that came back to their start (MODEL_CARD.md, forward-backward check).
                back, _, _ = self._run(cur, pos[ok], prev, fine=False)
                err = np.linalg.norm(back - pts[idx[ok]], axis=1)
                failed = ~(err <= self.config.fb_threshold)
                st[ok[failed]] = TrackStatus.FB_FAILED
        if guesses is not None and self.config.photometric_refine:
            ok = np.flatnonzero(st == TrackStatus.TRACKED)
            pos[ok] = self._best_of_guesses(prev, pts[idx[ok]], cur, pos[ok], guesses[idx[ok]])
        out_pts[idx] = pos
        status[idx] = st
        confidence[idx] = np.clip(conf, 0.0, 1.0)
        return TrackOutput(out_pts, status, confidence)

    def _best_of_guesses(
        self,
        prev: LearnedFeatures,
        points: np.ndarray,
        cur: LearnedFeatures,
        tracked: np.ndarray,
        guesses: np.ndarray,
    ) -> np.ndarray:
        """``tracked`` (M, 2), each point moved to where the polish from its guess ends when
        that position's affine-warped patch matches ``prev``'s better. The polish reaches
        only a few px, so a guess mends wrong matches the tracked position cannot."""
        refine, patches = self.config.refine, prev.patches
        polished = np.full_like(tracked, np.nan)
        with np.errstate(invalid="ignore"):  # NaN guesses: no candidate
            idx = np.flatnonzero(np.linalg.norm(tracked - guesses, axis=1) > GUESS_MIN_PX)
        if len(idx):
            pos, ok = refine_positions(
                prev.image, points[idx], cur.image, guesses[idx], refine, patches
            )
            ok &= np.linalg.norm(pos - tracked[idx], axis=1) > GUESS_MIN_PX
            polished[idx[ok]] = pos[ok]
        rows = np.flatnonzero(np.isfinite(polished[:, 0]))
        if not len(rows):
            return tracked
        window = refine.affine_window or refine.window
        score = affine_match_score(
            prev.image,
            np.concatenate([points[rows], points[rows]]),
            cur.image,
            np.concatenate([tracked[rows], polished[rows]]),
            window,
            refine.affine_iterations,
            patches,
        ).reshape(2, -1)
        better = score[1] > score[0]  # ties: the tracked position stays
        tracked = tracked.copy()
        tracked[rows[better]] = polished[rows[better]]
        return tracked

    # ----------------------------------------------------------------- detection
    @torch.inference_mode()
    def detect(
        self,
        features: LearnedFeatures,
        max_points: int,
        mask: np.ndarray | None = None,
        min_distance: float = 8.0,
    ) -> Detections:
        """XFeat keypoints: heatmap NMS, score = heatmap x reliability, then spread."""
        self._check_features(features, "features")
        if max_points <= 0:
            return Detections.empty()
        mask = check_mask(mask, features.shape)
        if mask is not None and not mask.any():
            return Detections.empty()
        h, w = features.shape
        heat = keypoint_heatmap(features.keypoint_logits)[..., :h, :w]
        k = int(self.config.nms_size)
        # NMS: a pixel is a peak where it equals its k x k maximum. cv2.dilate computes the
        # same as max_pool2d(k, stride=1, padding=k // 2), much faster on a full-size map.
        heat = heat.cpu()  # NMS (OpenCV) and the spread run on the CPU
        heat_np = np.ascontiguousarray(heat[0, 0].numpy())
        local_max = torch.from_numpy(cv2.dilate(heat_np, np.ones((k, k), np.uint8)))[None, None]
        peaks = (heat == local_max) & (heat > 0)
        ys, xs = torch.nonzero(peaks[0, 0], as_tuple=True)
        if len(xs) == 0:
            return Detections.empty()
        pts = torch.stack([xs, ys], -1).float()
        rel = sample_map(features.reliability.cpu(), pts[None], 8)[0, :, 0]
        scores = heat[0, 0, ys, xs] * rel
        # XFeat's threshold; when too few peaks pass it, all peaks compete (front-end refill).
        strong = heat[0, 0, ys, xs] > self.config.detection_threshold
        if int(strong.sum()) >= max_points:
            pts, scores = pts[strong], scores[strong]
        return select_spread(
            pts.numpy(), scores.numpy(), max_points, min_distance, features.shape, mask
        )
