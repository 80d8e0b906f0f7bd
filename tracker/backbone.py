"""XFeatBackbone: our module with the XFeat architecture (Potje et al., CVPR 2024).

A 1.5 M parameter CNN giving, at 1/8 resolution, 64-d dense descriptors, 65-channel
SuperPoint-style keypoint logits (64 pixel bins of each 8x8 cell + a dustbin) and a
reliability map, plus the 1/4-resolution ``block2`` features. Weights are converted
from the official release by ``scripts/convert_xfeat.py`` (see NOTICE).

Any image size: the normalised image is zero-padded to multiples of 32 (never
resized) and the outputs are cropped back to ``ceil(H/8) x ceil(W/8)`` cells.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval


class ConvBlock(nn.Module):
    """Conv2d -> BatchNorm (no affine) -> ReLU."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, stride: int = 1, padding: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, stride=stride, padding=padding, bias=False)
        self.bn = nn.BatchNorm2d(cout, affine=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


def _mlp_bn(dims: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers += [nn.BatchNorm1d(b, affine=False), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


@dataclass
class BackboneOutput:
    """Dense maps of one batch of images (cropped to the unpadded image)."""

    feats: torch.Tensor  # (B, 64, ceil(H/8), ceil(W/8)) raw descriptors (not normalised)
    keypoint_logits: torch.Tensor  # (B, 65, ceil(H/8), ceil(W/8))
    reliability: torch.Tensor  # (B, 1, ceil(H/8), ceil(W/8)) in [0, 1]
    fine: torch.Tensor | None  # (B, 24, ceil(H/4), ceil(W/4)) block2 features, or None
    image_size: tuple[int, int]  # (H, W) of the input


class XFeatBackbone(nn.Module):
    """The XFeat network; ``forward`` takes grey images (B, 1, H, W), any value range."""

    descriptor_dim = 64
    fine_dim = 24

    def __init__(self) -> None:
        super().__init__()
        self.channels_last = False  # set by `fused_for_inference`
        self.norm = nn.InstanceNorm2d(1)
        self.skip = nn.Sequential(nn.AvgPool2d(4, stride=4), nn.Conv2d(1, 24, 1))
        self.block1 = nn.Sequential(
            ConvBlock(1, 4), ConvBlock(4, 8, stride=2), ConvBlock(8, 8), ConvBlock(8, 24, stride=2)
        )
        self.block2 = nn.Sequential(ConvBlock(24, 24), ConvBlock(24, 24))
        self.block3 = nn.Sequential(
            ConvBlock(24, 64, stride=2), ConvBlock(64, 64), ConvBlock(64, 64, 1, padding=0)
        )
        self.block4 = nn.Sequential(
            ConvBlock(64, 64, stride=2), ConvBlock(64, 64), ConvBlock(64, 64)
        )
        self.block5 = nn.Sequential(
            ConvBlock(64, 128, stride=2),
            ConvBlock(128, 128),
            ConvBlock(128, 128),
            ConvBlock(128, 64, 1, padding=0),
        )
        self.fusion = nn.Sequential(ConvBlock(64, 64), ConvBlock(64, 64), nn.Conv2d(64, 64, 1))
        self.reliability_head = nn.Sequential(
            ConvBlock(64, 64, 1, padding=0), ConvBlock(64, 64, 1, padding=0), nn.Conv2d(64, 1, 1)
        )
        self.keypoint_head = nn.Sequential(
            ConvBlock(64, 64, 1, padding=0),
            ConvBlock(64, 64, 1, padding=0),
            ConvBlock(64, 64, 1, padding=0),
            nn.Conv2d(64, 65, 1),
        )
        # XFeat's pretrained fine matcher: concat of two 64-d descriptors -> 8x8 offset logits.
        self.fine_matcher = _mlp_bn([128, 512, 512, 512, 512, 64])

    @staticmethod
    def _cells(x: torch.Tensor, size: int = 8) -> torch.Tensor:
        """(B, 1, H, W) -> (B, size*size, H/size, W/size), bin index = dy * size + dx."""
        b, c, h, w = x.shape
        x = x.reshape(b, c, h // size, size, w // size, size)
        return x.permute(0, 1, 3, 5, 2, 4).reshape(b, c * size * size, h // size, w // size)

    def forward(self, image: torch.Tensor, with_fine: bool = True) -> BackboneOutput:
        if image.ndim != 4 or image.shape[1] != 1:
            raise ValueError(
                f"XFeatBackbone expects (B, 1, H, W) grey images, got {tuple(image.shape)}"
            )
        h, w = image.shape[-2:]
        with torch.no_grad():
            x = self.norm(image.float())
        ph, pw = (-h) % 32, (-w) % 32
        if ph or pw:  # zero = the mean of the normalised image, as the convs' own padding
            x = F.pad(x, (0, pw, 0, ph))
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x1 = self.block1(x)
        x2 = self.block2(x1 + self.skip(x))
        x3 = self.block3(x2)
        x4 = self.block4(x3)
        x5 = self.block5(x4)
        size = x3.shape[-2:]
        x4 = F.interpolate(x4, size, mode="bilinear")
        x5 = F.interpolate(x5, size, mode="bilinear")
        feats = self.fusion(x3 + x4 + x5)
        reliability = torch.sigmoid(self.reliability_head(feats))
        keypoints = self.keypoint_head(self._cells(x))
        hc, wc = -(-h // 8), -(-w // 8)
        return BackboneOutput(
            feats=feats[..., :hc, :wc],
            keypoint_logits=keypoints[..., :hc, :wc],
            reliability=reliability[..., :hc, :wc],
            fine=x2[..., : -(-h // 4), : -(-w // 4)] if with_fine else None,
            image_size=(int(h), int(w)),
        )


def fused_for_inference(backbone: XFeatBackbone) -> XFeatBackbone:
    """An inference copy: each ConvBlock's BatchNorm folded into its conv, channels-last.

    The same function to float rounding (~1e-5 relative) and faster on a CPU; the
    original is left untouched (training, which may fine-tune, keeps the BatchNorms).
    """
    fused = copy.deepcopy(backbone).eval()
    for block in fused.modules():
        if isinstance(block, ConvBlock) and isinstance(block.bn, nn.BatchNorm2d):
            block.conv = fuse_conv_bn_eval(block.conv, block.bn)
            block.bn = nn.Identity()
    fused.channels_last = True
    return fused.to(memory_format=torch.channels_last)


def keypoint_heatmap(logits: torch.Tensor) -> torch.Tensor:
    """65-channel logits (B, 65, Hc, Wc) -> full-resolution heatmap (B, 1, 8 Hc, 8 Wc)."""
    prob = F.softmax(logits, dim=1)[:, :64]
    b, _, hc, wc = prob.shape
    prob = prob.reshape(b, 8, 8, hc, wc).permute(0, 3, 1, 4, 2)
    return prob.reshape(b, 1, hc * 8, wc * 8)


def xfeat_key_map(xfeat_keys: list[str]) -> dict[str, str]:
    """Map the official XFeatModel state-dict names to ours (used by the conversion script)."""
    renames = {"skip1.": "skip.", "block_fusion.": "fusion.", "heatmap_head.": "reliability_head."}
    out = {}
    for key in xfeat_keys:
        new = key
        for a, b in renames.items():
            if new.startswith(a):
                new = b + new[len(a) :]
        new = new.replace(".layer.0.", ".conv.").replace(".layer.1.", ".bn.")
        out[key] = new
    return out
