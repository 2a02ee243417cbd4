"""Deterministic evaluation episodes: the actor's most probable candidate (paper 3.3.2)."""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type


@torch.no_grad()
def evaluate(env: EnvBase, policy, episodes: int, max_steps: int = 100_000) -> float:
    """Mean undiscounted return of ``episodes`` deterministic episodes."""
    returns = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            rollout = env.rollout(max_steps, policy, break_when_any_done=True)
            returns.append(rollout["next", "reward"].sum().item())
    return sum(returns) / len(returns)
