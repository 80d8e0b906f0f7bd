"""Our checkpoint format: one ``torch.save`` dict of plain tensors, loaded ``weights_only``.

{"format": "vo_front.tracker", "version": 1, "config": {...}, "meta": {...},
 "backbone": state_dict | None, "model": state_dict | None}
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from tracker.errors import CheckpointError

FORMAT = "vo_front.tracker"
VERSION = 1


def _state(module: nn.Module | None, half: bool) -> dict[str, torch.Tensor] | None:
    if module is None:
        return None
    out = {}
    for key, value in module.state_dict().items():
        value = value.detach().cpu()
        if half and value.is_floating_point():
            value = value.half()
        out[key] = value.clone()
    return out


def save_checkpoint(
    path: str | Path,
    backbone: nn.Module | None,
    model: nn.Module | None,
    config: dict[str, Any] | None = None,
    meta: dict[str, Any] | None = None,
    half: bool = False,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write backbone / model weights + config; ``half`` stores floats as fp16."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "config": dict(config or {}),
        "meta": dict(meta or {}),
        "backbone": _state(backbone, half),
        "model": _state(model, half),
    }
    if extra:
        blob.update(extra)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)  # atomic: a crash never leaves a truncated checkpoint behind
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by `save_checkpoint`; CheckpointError names the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: file not found; pass an existing .pt file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, pickle of foreign objects, not a torch file
        raise CheckpointError(
            f"checkpoint {path}: cannot be read ({type(exc).__name__}: {str(exc)[:120]}); "
            "the file is truncated, corrupted or not a vo_front tracker checkpoint"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {path}: not a vo_front tracker checkpoint (no format tag {FORMAT!r}); "
            "convert XFeat weights with scripts/convert_xfeat.py or export with "
            "python -m tracker.train export"
        )
    if blob.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path}: version {blob.get('version')}, expected {VERSION}"
        )
    return blob


def load_state(
    module: nn.Module, state: dict[str, torch.Tensor] | None, path: str | Path, part: str
):
    """Load ``state`` into ``module`` (fp16 -> its dtype); a misfit raises CheckpointError."""
    if state is None:
        raise CheckpointError(f"checkpoint {path}: holds no {part} weights")
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        detail = "; ".join(
            f"{name}: {', '.join(keys[:3])}{' ...' if len(keys) > 3 else ''}"
            for name, keys in (("missing", missing), ("unexpected", unexpected), ("shape", wrong))
            if keys
        )
        raise CheckpointError(
            f"checkpoint {path}: {part} weights do not fit this architecture ({detail}); "
            "the file was made for another model configuration"
        )
    module.load_state_dict({k: v.to(own[k].dtype) for k, v in state.items()}, strict=True)
