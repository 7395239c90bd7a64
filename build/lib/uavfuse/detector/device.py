"""The torch device a detector runs on, from a setting: one rule for inference, the bench and detect.

``cpu``; ``gpu`` or ``cuda`` (the current CUDA device) and ``cuda:<i>``; ``auto`` (CUDA when available,
else the CPU); or a ``torch.device``. Lightning resolves ``trainer.accelerator`` for training itself;
this is for the code that moves networks and tensors by hand.
"""

from __future__ import annotations

import torch

from uavfuse.errors import ConfigError


def resolve_device(spec: str | torch.device) -> torch.device:
    """The device for ``spec`` (module docs); ConfigError for an unknown spec or CUDA without a GPU."""
    if isinstance(spec, torch.device):
        device = spec
    elif spec == "auto":
        device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    elif spec == "gpu":
        device = torch.device("cuda")
    else:
        try:
            device = torch.device(spec)
        except (RuntimeError, TypeError) as err:
            raise ConfigError(f"device must be cpu, gpu, cuda[:i] or auto, got {spec!r}") from err
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device must be cpu or cuda, got {spec!r}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {spec!r} asks for CUDA, but no CUDA device is available")
    return device
