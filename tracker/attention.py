"""Linear attention (Katharopoulos et al. 2020) and the LoFTR-style encoder layer."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def feature_map(x: torch.Tensor) -> torch.Tensor:
    """phi(x) = elu(x) + 1, a positive kernel feature map."""
    return F.elu(x) + 1.0


def linear_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, eps: float = 1e-6
) -> torch.Tensor:
    """Multi-head linear attention; q (B, L, H, D), k / v (B, S, H, D) -> (B, L, H, D).

    Computes ``phi(K)^T V`` first (an (H, D, D) summary), so no L x S matrix is formed.
    """
    q, k = feature_map(q), feature_map(k)
    kv = torch.einsum("bshd,bshv->bhdv", k, v)
    z = 1.0 / (torch.einsum("blhd,bhd->blh", q, k.sum(dim=1)) + eps)
    return torch.einsum("blhd,bhdv,blh->blhv", q, kv, z)


def quadratic_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, eps: float = 1e-6
) -> torch.Tensor:
    """The same attention in its explicit form (for tests): weights phi(q).phi(k) / sum."""
    q, k = feature_map(q), feature_map(k)
    w = torch.einsum("blhd,bshd->bhls", q, k)
    w = w / (w.sum(dim=-1, keepdim=True) + eps)
    return torch.einsum("bhls,bshd->blhd", w, v)


class EncoderLayer(nn.Module):
    """LoFTR layer: q/k/v/merge (no bias) -> LayerNorm -> MLP(concat[x, msg]) -> LayerNorm -> +x.

    ``identity_init`` zeroes the gain of the last LayerNorm, so a new layer returns its input.
    """

    def __init__(self, d_model: int, num_heads: int, identity_init: bool = True) -> None:
        super().__init__()
        if d_model % num_heads:
            raise ValueError(f"d_model {d_model} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.q_proj = nn.Linear(d_model, d_model, bias=False)
        self.k_proj = nn.Linear(d_model, d_model, bias=False)
        self.v_proj = nn.Linear(d_model, d_model, bias=False)
        self.merge = nn.Linear(d_model, d_model, bias=False)
        self.mlp = nn.Sequential(
            nn.Linear(2 * d_model, 2 * d_model, bias=False),
            nn.ReLU(inplace=True),
            nn.Linear(2 * d_model, d_model, bias=False),
        )
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        if identity_init:
            nn.init.zeros_(self.norm2.weight)

    def forward(self, x: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        h = self.num_heads
        q = self.q_proj(x).view(b, n, h, d // h)
        k = self.k_proj(source).view(b, source.shape[1], h, d // h)
        v = self.v_proj(source).view(b, source.shape[1], h, d // h)
        message = linear_attention(q, k, v).reshape(b, n, d)
        message = self.norm1(self.merge(message))
        message = self.norm2(self.mlp(torch.cat([x, message], dim=-1)))
        return x + message
