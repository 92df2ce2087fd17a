"""numpy <-> torch at the network's door, and freezing a network for inference."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def device_of(model: nn.Module) -> torch.device:
    """Where the network's parameters live (the prior and the solvers stay on the CPU)."""
    return next(model.parameters()).device


def to_tensor(x: np.ndarray | None, device: torch.device | str) -> torch.Tensor | None:
    """A float32 tensor on ``device`` from any numeric array (None stays None)."""
    return None if x is None else torch.from_numpy(x.astype(np.float32)).to(device)


def to_numpy(x: torch.Tensor) -> np.ndarray:
    """A detached CPU copy of a tensor as a numpy array, whatever its device or grad state."""
    return x.detach().cpu().numpy()


def freeze(model: nn.Module) -> nn.Module:
    """Evaluation mode and no gradients, in place; returns the model."""
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model
