"""The NaN/inf guard: a run stops at the first non-finite loss or parameter, and what it saves is
the state from before the update that broke it."""

from __future__ import annotations

import copy

import torch
from torch.utils._pytree import tree_map

from cbdpi.errors import NonFiniteLossError


def _clone(value):
    return value.detach().clone() if isinstance(value, torch.Tensor) else copy.deepcopy(value)


class NonFiniteGuard:
    """``remember(state)`` before each update keeps a copy of the learning state (networks and
    optimisers: a few MB, ~1% of an update's time); ``check(loss, num_updates)`` after it raises
    ``NonFiniteLossError`` naming the first non-finite parameter; ``last_good`` is the copy to save."""

    def __init__(self):
        self.last_good: dict | None = None

    def remember(self, state: dict) -> None:
        self.last_good = tree_map(_clone, state)

    @staticmethod
    def check(module: torch.nn.Module, num_updates: int) -> None:
        params = [p for p in module.parameters()]
        if not params or bool(torch.stack([p.detach().isfinite().all() for p in params]).all()):
            return
        for name, param in module.named_parameters():
            if not bool(param.detach().isfinite().all()):
                raise NonFiniteLossError(
                    f"parameter {name} became non-finite during update {num_updates}: "
                    "lower the learning rates or check rewards/observations for NaN"
                )
