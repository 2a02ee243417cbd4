"""The NaN/inf guard: a run stops at the first non-finite loss or parameter, and what it saves is
the state from before the update that broke it."""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch.utils._pytree import tree_map

from cbdpi.errors import NonFiniteLossError


def _clone(value):
    # tree_map rebuilds every dict, list and tuple; of the leaves only tensors and arrays can
    # change in place (the rest of a state dict: numbers, strings, None)
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, np.ndarray):
        return value.copy()
    return value if isinstance(value, (int, float, str, bool, type(None))) else copy.deepcopy(value)


class NonFiniteGuard:
    """``remember(state)`` before each update keeps a copy of the learning state (networks and
    optimisers: a few MB; ~2 ms, 3% of a Pendulum update); ``check(loss, num_updates)`` after it raises
    ``NonFiniteLossError`` naming the first non-finite parameter; ``last_good`` is the copy to save."""

    def __init__(self):
        self.last_good: dict | None = None

    def remember(self, state: dict) -> None:
        self.last_good = tree_map(_clone, state)

    @staticmethod
    def check(module: torch.nn.Module, num_updates: int) -> None:
        params = [p.detach() for p in module.parameters()]
        # one fused pass over all of them: a NaN or inf makes the total norm non-finite (so can
        # finite values whose norm overflows, which the exact check below then clears)
        if not params or bool(torch.nn.utils.get_total_norm(params).isfinite()):
            return
        for name, param in module.named_parameters():
            if not bool(param.detach().isfinite().all()):
                raise NonFiniteLossError(
                    f"parameter {name} became non-finite during update {num_updates}: "
                    "lower the learning rates or check rewards/observations for NaN"
                )
