"""TransformerTracker: the model of "Keypoints Tracking via Transformer Networks".

Reads top to bottom like the forward pass:
  query descriptors (bilinear in image 1's XFeat map) and image 2's cells
  -> TokenEncoder: projection to d_model + MLP positional encoding, OCL token appended
  -> N x [self, cross] linear-attention EncoderLayers
  -> CoarseMatcher: cosine similarity / temperature + softmax over the HW/64 + 1 tokens,
     argmax cell (no Sinkhorn: several points may land in one cell), 3x3 soft-argmax
     (`coarse_decision`: only the 9 + 1 probabilities it uses are formed at inference)
  -> FineRegressor: correlation of the query with a window of 1/4-resolution features
     around the coarse position, soft-argmax -> sub-pixel position.

Identity initialisation: the projection starts as a scaled identity, the positional MLP
and every layer's last LayerNorm gain at zero, so an untrained model scores image 2's
cells exactly by XFeat descriptor cosine similarity: training starts from plain XFeat matching.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from tracker.attention import EncoderLayer

default_conf: dict[str, Any] = {
    "descriptor_dim": 64,  # XFeat descriptors
    "fine_input_dim": 24,  # XFeat block2 channels (1/4 resolution)
    "d_model": 64,
    "num_heads": 4,
    "num_layers": 2,  # each = one self + one cross layer
    "pos_hidden": 32,
    "temperature": 0.05,  # initial similarity temperature (learned)
    "ocl_bias": 0.0,  # logit offset of the OCL token (learned); ~0 vs ~18 for a match
    "fine_dim": 32,
    "fine_radius": 4,  # fine window: offsets -r..r px around the coarse position, 1 px apart
    "fine_temperature": 0.1,
    "identity_init": True,
}


def sample_map(fmap: torch.Tensor, points: torch.Tensor, stride: int) -> torch.Tensor:
    """Bilinear sample (B, C, h, w) at pixel points (B, N, 2) of a map with ``stride`` -> (B, N, C).

    Cell j of a stride-s map covers pixels s*j .. s*j+s-1 (centre s*j + (s-1)/2).
    """
    h, w = fmap.shape[-2:]
    grid = torch.stack(
        [
            (points[..., 0] + 0.5) / (w * stride) * 2 - 1,
            (points[..., 1] + 0.5) / (h * stride) * 2 - 1,
        ],
        dim=-1,
    )
    out = F.grid_sample(
        fmap,
        grid[:, :, None].to(fmap.dtype),
        mode="bilinear",
        padding_mode="border",
        align_corners=False,
    )
    return out[..., 0].transpose(1, 2)


def full_precision(like: torch.Tensor):
    """Autocast off on ``like``'s device: the matching and regression stay in float32."""
    return torch.autocast(like.device.type, enabled=False)


def cell_centres(h: int, w: int, device=None) -> torch.Tensor:
    """Pixel centres (h*w, 2) of the 8x8 cells of an (h, w) grid, row-major."""
    ys, xs = torch.meshgrid(
        torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij"
    )
    return torch.stack([xs, ys], -1).reshape(-1, 2).float() * 8 + 3.5


def normalize_points(points: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Pixels -> about [-1, 1], by the longer side of the (8h, 8w) padded image."""
    size = points.new_tensor([8.0 * w, 8.0 * h])
    return (points - size / 2) / (size.max() / 2)


class TokenEncoder(nn.Module):
    """Descriptor projection + MLP positional encoding: f = W d + MLP(p)."""

    def __init__(self, conf: dict[str, Any]) -> None:
        super().__init__()
        din, d = conf["descriptor_dim"], conf["d_model"]
        self.proj = nn.Linear(din, d)
        self.pos = nn.Sequential(
            nn.Linear(2, conf["pos_hidden"]),
            nn.ReLU(inplace=True),
            nn.Linear(conf["pos_hidden"], d),
        )
        if conf["identity_init"]:
            with torch.no_grad():  # unit descriptors -> tokens of per-element scale ~1
                self.proj.weight.zero_()
                k = min(din, d)
                self.proj.weight[:k, :k] = torch.eye(k) * math.sqrt(d)
                self.proj.bias.zero_()
                nn.init.zeros_(self.pos[2].weight)
                nn.init.zeros_(self.pos[2].bias)

    def forward(self, desc: torch.Tensor, points_norm: torch.Tensor) -> torch.Tensor:
        return self.proj(desc) + self.pos(points_norm)


class AttentionStack(nn.Module):
    """N x [self, cross] linear-attention layers between query tokens and image-2 tokens."""

    def __init__(self, conf: dict[str, Any]) -> None:
        super().__init__()
        d, h, init = conf["d_model"], conf["num_heads"], conf["identity_init"]
        self.self_layers = nn.ModuleList(
            EncoderLayer(d, h, init) for _ in range(conf["num_layers"])
        )
        self.cross_layers = nn.ModuleList(
            EncoderLayer(d, h, init) for _ in range(conf["num_layers"])
        )

    def image_self(self, x2: torch.Tensor) -> torch.Tensor:
        """The first self layer on the image-2 tokens: it does not depend on the queries."""
        return self.self_layers[0](x2, x2)

    def forward(self, x1: torch.Tensor, x2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both token sets through the stack; ``x2`` has been through `image_self` already."""
        for i, (self_layer, cross_layer) in enumerate(
            zip(self.self_layers, self.cross_layers, strict=True)
        ):
            x1 = self_layer(x1, x1)
            if i:
                x2 = self_layer(x2, x2)
            x1 = cross_layer(x1, x2)
            x2 = cross_layer(x2, x1)
        return x1, x2


class CoarseMatcher(nn.Module):
    """Cosine similarity / learned temperature of each query to the cells and the OCL token,
    softmax over both, decided by `coarse_decision`."""

    query_block = 128  # queries per block: a 128 x h*w logit block stays in the CPU cache

    def __init__(self, conf: dict[str, Any]) -> None:
        super().__init__()
        self.log_temperature = nn.Parameter(torch.tensor(math.log(conf["temperature"])))
        self.ocl_bias = nn.Parameter(torch.tensor(float(conf["ocl_bias"])))

    def forward(
        self,
        x1: torch.Tensor,
        x2: torch.Tensor,
        h: int,
        w: int,
        with_log_prob: bool = False,
        search: tuple[torch.Tensor, float] | None = None,
    ) -> dict[str, torch.Tensor]:
        """`coarse_decision` of queries ``x1`` (B, N, d) among ``x2`` (B, h*w + 1, d), whose
        last token is OCL; ``with_log_prob`` adds the (B, N, h*w + 1) log-probabilities.

        ``search`` = (centres (B, N, 2) px, radius px): each query competes only among the
        cells whose centre lies within the radius of its own centre (and the OCL token); a
        NaN centre searches the whole image. Inference only: training sees every cell.

        Runs over blocks of queries (every output is per query, so the blocks are exact):
        the 640x480 logit matrix (512 x 4800) does not fit in the cache, a block does.
        """
        q = F.normalize(x1, dim=-1) / self.log_temperature.exp()
        k = F.normalize(x2, dim=-1)
        k_cells, k_ocl = k[:, :-1].transpose(1, 2), k[:, -1:]
        grid = cell_centres(h, w, x1.device) if search is not None else None
        blocks = []
        for i in range(0, max(q.shape[1], 1), self.query_block):
            qb = q[:, i : i + self.query_block]
            cells = torch.bmm(qb, k_cells)
            if search is not None:
                centres, radius = search
                d2 = torch.cdist(centres[:, i : i + self.query_block], grid[None]).square_()
                cells = cells.masked_fill(d2 > radius**2, float("-inf"))
            ocl = (qb * k_ocl).sum(-1) + self.ocl_bias
            block = coarse_decision(cells, ocl, h, w)
            if with_log_prob:
                block["log_prob"] = coarse_log_prob(cells, ocl)
            blocks.append(block)
        return {key: torch.cat([b[key] for b in blocks], dim=1) for key in blocks[0]}


def coarse_log_prob(cells: torch.Tensor, ocl: torch.Tensor) -> torch.Tensor:
    """Log-softmax over the cells + OCL (B, N, M + 1), last column OCL (the training loss)."""
    return F.log_softmax(torch.cat([cells, ocl[..., None]], dim=-1), dim=-1)


def coarse_decision(
    cells: torch.Tensor, ocl: torch.Tensor, h: int, w: int
) -> dict[str, torch.Tensor]:
    """Best cell, 3x3 soft-argmax and OCL decision of the softmax over [cells, OCL].

    From the logits (``cells`` (B, N, h*w), ``ocl`` (B, N)): one max and one log-sum-exp
    over the cells, and only the 9 + 1 probabilities used are exponentiated; the full
    probability matrix is never formed. Returns ``coarse`` (B, N, 2) pixels, ``confidence``
    (the 3x3 probability mass), ``p_ocl`` and ``is_ocl`` (the OCL token is the argmax).
    """
    best_val, best = cells.max(dim=-1)
    top = torch.maximum(best_val, ocl).detach()  # any shift is exact; this one avoids overflow
    lse = top + torch.log(torch.exp(cells - top[..., None]).sum(-1) + torch.exp(ocl - top))
    by, bx = best // w, best % w
    d = torch.tensor([-1, 0, 1], device=cells.device)
    ny = (by[..., None, None] + d[:, None]).expand(*best.shape, 3, 3)
    nx = (bx[..., None, None] + d[None, :]).expand(*best.shape, 3, 3)
    valid = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
    idx = (ny.clamp(0, h - 1) * w + nx.clamp(0, w - 1)).flatten(-2)
    wgt = torch.exp(cells.gather(-1, idx) - lse[..., None]) * valid.flatten(-2)
    mass = wgt.sum(-1)
    centres = torch.stack([nx, ny], -1).flatten(-3, -2).to(cells.dtype) * 8 + 3.5
    pos = (wgt[..., None] * centres).sum(-2) / mass.clamp_min(1e-12)[..., None]
    return {
        "coarse": pos,
        "confidence": mass,
        "p_ocl": torch.exp(ocl - lse),
        "is_ocl": ocl >= best_val,
    }


class FineRegressor(nn.Module):
    """Sub-pixel refinement: correlate the query's fine descriptor with a (2r+1)^2 window.

    Fine descriptors: a 1/4-resolution map W_a block2 + upsample(W_b descriptors), built
    once per call in channels-last layout (grid_sample is faster on it), then sampled
    bilinearly at the query and at the window positions.
    """

    def __init__(self, conf: dict[str, Any]) -> None:
        super().__init__()
        self.radius = int(conf["fine_radius"])
        self.proj_fine = nn.Conv2d(conf["fine_input_dim"], conf["fine_dim"], 1)
        self.proj_coarse = nn.Conv2d(conf["descriptor_dim"], conf["fine_dim"], 1, bias=False)
        self.context = nn.Linear(conf["d_model"], conf["fine_dim"])
        nn.init.zeros_(self.context.weight)
        nn.init.zeros_(self.context.bias)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(conf["fine_temperature"])))
        r = torch.arange(-self.radius, self.radius + 1, dtype=torch.float32)
        oy, ox = torch.meshgrid(r, r, indexing="ij")
        self.register_buffer("offsets", torch.stack([ox, oy], -1).reshape(-1, 2), persistent=False)

    def fine_map(self, fine: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        """(B, fine_dim, H/4, W/4) fine descriptor map of one image."""
        coarse = F.interpolate(self.proj_coarse(feats), size=fine.shape[-2:], mode="bilinear")
        return (self.proj_fine(fine) + coarse).contiguous(memory_format=torch.channels_last)

    def forward(self, map1, points1, map2, coarse, query_token) -> torch.Tensor:
        """Refined positions (B, N, 2) = coarse + soft-argmax offset in [-r, r] px.

        ``map1`` / ``map2``: the images' `fine_map` outputs.
        """
        b, n, _ = points1.shape
        q = sample_map(map1, points1, 4) + self.context(query_token)
        window = coarse[:, :, None, :] + self.offsets  # (B, N, K, 2)
        k = self.offsets.shape[0]
        f2 = sample_map(map2, window.reshape(b, n * k, 2), 4)
        f2 = F.normalize(f2.contiguous().view(b, n, k, -1), dim=-1)
        corr = (f2 * F.normalize(q, dim=-1)[:, :, None]).sum(-1)
        weights = torch.softmax(corr / self.log_temperature.exp(), dim=-1)
        return coarse + weights @ self.offsets


class TransformerTracker(nn.Module):
    """Track query points of image 1 into image 2 given both images' XFeat maps."""

    default_conf = default_conf

    def __init__(self, conf: dict[str, Any] | None = None) -> None:
        super().__init__()
        unknown = set(conf or {}) - set(default_conf)
        if unknown:
            raise ValueError(f"TransformerTracker: unknown config keys {sorted(unknown)}")
        self.conf = {**default_conf, **(conf or {})}
        self.encoder = TokenEncoder(self.conf)
        self.ocl_token = nn.Parameter(torch.zeros(self.conf["d_model"]))
        nn.init.normal_(self.ocl_token, std=0.02)
        self.attention = AttentionStack(self.conf)
        self.coarse = CoarseMatcher(self.conf)
        self.fine = FineRegressor(self.conf)

    def forward_coarse(
        self, feats1, points1, feats2, with_log_prob: bool = True
    ) -> dict[str, torch.Tensor]:
        """Coarse stage; feats (B, 64, h, w) raw XFeat maps, points1 (B, N, 2) pixels.

        ``with_log_prob``: also the full (B, N, h*w + 1) log-probabilities (training loss).
        """
        f1n, f2n = F.normalize(feats1, dim=1), F.normalize(feats2, dim=1)
        out = self.match_coarse(f1n, points1, f2n, with_log_prob)
        out.update(f1n=f1n, f2n=f2n)
        return out

    def image_tokens(self, f2n: torch.Tensor) -> torch.Tensor:
        """Image-2 tokens (B, h*w + 1, d): encoder, OCL token, first self layer.

        They depend on image 2 alone, so a tracker makes them once per frame (`match_coarse`'s
        ``tokens2``) for every call that tracks into that frame.
        """
        b, _, h2, w2 = f2n.shape
        desc2 = f2n.flatten(2).transpose(1, 2)
        centres = cell_centres(h2, w2, f2n.device).expand(b, -1, -1)
        x2 = self.encoder(desc2, normalize_points(centres, h2, w2))
        x2 = torch.cat([x2, self.ocl_token.expand(b, 1, -1)], dim=1)
        return self.attention.image_self(x2)

    def match_coarse(
        self, f1n, points1, f2n, with_log_prob: bool = False, tokens2=None, search=None
    ) -> dict[str, torch.Tensor]:
        """`forward_coarse` on unit-normalised maps (a tracker normalises each frame once);
        ``tokens2``: `image_tokens` (f2n) made earlier, or None; ``search``: see
        `CoarseMatcher.forward`."""
        h1, w1 = f1n.shape[-2:]
        h2, w2 = f2n.shape[-2:]
        desc1 = F.normalize(sample_map(f1n, points1, 8), dim=-1)
        x1 = self.encoder(desc1, normalize_points(points1, h1, w1))
        x2 = self.image_tokens(f2n) if tokens2 is None else tokens2
        x1, x2 = self.attention(x1, x2)
        with full_precision(x1):  # under GPU autocast the network ran in bf16 / fp16
            x1, x2 = x1.float(), x2.float()
            out = self.coarse(x1, x2, h2, w2, with_log_prob, search)
        out["query_token"] = x1
        return out

    def forward(
        self, feats1, points1, feats2, fine1=None, fine2=None, coarse_frozen: bool = False
    ) -> dict[str, torch.Tensor]:
        """Coarse (and, with the 1/4-res ``fine`` maps, fine) tracking; see module docstring.

        ``coarse_frozen``: the coarse stage runs without gradients (fine-stage training).
        """
        with torch.set_grad_enabled(torch.is_grad_enabled() and not coarse_frozen):
            out = self.forward_coarse(feats1, points1, feats2)
        if fine1 is not None and fine2 is not None:
            out["fine"] = self.refine(out, fine1, points1, fine2, detach=coarse_frozen)
        return out

    def refine(self, out, fine1, points1, fine2, detach: bool = False, maps=None) -> torch.Tensor:
        """Fine stage from `forward_coarse`'s output; ``maps`` = cached (map1, map2) or None."""
        coarse, token = out["coarse"], out["query_token"]
        if detach:
            coarse, token = coarse.detach(), token.detach()
        with full_precision(coarse):
            if maps is None:
                maps = (
                    self.fine.fine_map(fine1, out["f1n"]),
                    self.fine.fine_map(fine2, out["f2n"]),
                )
            return self.fine(maps[0], points1, maps[1], coarse, token)
