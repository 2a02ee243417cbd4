"""The action box ``[low, high]`` that uniform actions are drawn from (paper 3.2.1, 3.3, 3.3.2)."""

from __future__ import annotations

import torch
from torch import nn


class ActionBox(nn.Module):
    """Bounds of a continuous action space, kept as buffers so they follow ``.to(device)``."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        low = torch.as_tensor(low, dtype=torch.float32).flatten()
        high = torch.as_tensor(high, dtype=torch.float32).flatten()
        if low.shape != high.shape:
            raise ValueError(f"action bounds differ in shape: {tuple(low.shape)} vs {tuple(high.shape)}")
        if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
            raise ValueError("action bounds must be finite: uniform actions need a bounded box")
        if not (high > low).all():
            raise ValueError("every action dimension needs high > low")
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    @property
    def dim(self) -> int:
        return self.low.numel()

    def sample(self, *shape: int, candidate_major: bool = False) -> torch.Tensor:
        """Uniform actions of shape ``[*shape, dim]``.

        ``candidate_major``: stored as ``[*shape[:-1], dim, shape[-1]]`` and returned as a
        transposed view, the layout the compiled candidate evaluations read contiguously
        (``stacked.candidate_outputs``); same shape and distribution either way.
        """
        if not candidate_major:
            u = torch.rand(*shape, self.dim, device=self.low.device)
            return self.low + (self.high - self.low) * u
        *lead, k = shape
        u = torch.rand(*lead, self.dim, k, device=self.low.device)
        return (self.low[:, None] + (self.high - self.low)[:, None] * u).transpose(-1, -2)

    def clip(self, action: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(action, self.high), self.low)
