"""Where the learned tracker's tensors run: device selection and GPU autocast."""

from __future__ import annotations

import contextlib

import torch

from tracker.errors import TrackerInputError

DEVICES = ("auto", "cpu", "cuda", "mps")
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}


def mps_available() -> bool:
    """Whether torch has a usable Apple Metal (MPS) backend."""
    mps = getattr(torch.backends, "mps", None)
    return bool(mps is not None and mps.is_available())


def select_device(name: str) -> torch.device:
    """The device called ``name`` (``DEVICES``): ``auto`` picks CUDA, then MPS, then the CPU;
    a named GPU that is not there is a TrackerInputError (no silent fallback)."""
    name = str(name).lower()
    if name not in DEVICES:
        raise TrackerInputError(f"device {name!r}: use one of {', '.join(DEVICES)}")
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        return torch.device("mps") if mps_available() else torch.device("cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrackerInputError(
            "device cuda: CUDA is not available to torch here (no GPU, or a CPU-only torch "
            f"{torch.__version__}); use --device cpu or auto"
        )
    if name == "mps" and not mps_available():
        raise TrackerInputError(
            "device mps: Apple's MPS backend is not available to torch here; use --device cpu "
            "or auto"
        )
    return torch.device(name)


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``precision`` (``PRECISIONS``) on ``device``; the CPU runs fp32."""
    if precision not in PRECISIONS:
        raise TrackerInputError(f"precision {precision!r}: use one of {', '.join(PRECISIONS)}")
    return None if device.type == "cpu" else PRECISIONS[precision]


def autocast(device: torch.device, dtype: torch.dtype | None):
    """``torch.autocast`` to ``dtype`` on ``device``, or nothing when ``dtype`` is None."""
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)
