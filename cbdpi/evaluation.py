"""Deterministic evaluation episodes: the actor's most probable candidate (paper 3.3.2)."""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp


@torch.no_grad()
def evaluate(env: EnvBase, policy, episodes: int, max_steps: int = 100_000) -> float:
    """Mean undiscounted return of ``episodes`` deterministic episodes (each at most ``max_steps``).

    A step loop that keeps only the running return, not ``env.rollout``: a rollout keeps every
    step's tensordict until the episode ends, and those small long-lived allocations between the
    actor's large short-lived ones fragment glibc's heap (a 5-episode MountainCar evaluation,
    999 steps each, grew the process to 11 GB).
    """
    returns = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            td = env.reset()
            total = 0.0
            for _ in range(max_steps):
                td = env.step(policy(td))
                total += float(td["next", "reward"].sum())
                if bool(td["next", "done"].any()):
                    break
                td = step_mdp(td, exclude_action=True)
            returns.append(total)
    return sum(returns) / len(returns)
