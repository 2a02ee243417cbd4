"""Deterministic evaluation episodes: the actor's most probable candidate (paper 3.3.2).

Every evaluation of a run plays the same start states with the same random draws: the eval env
and torch's generator (the discriminator's 4096 candidates) are re-seeded with one fixed seed
before it, inside ``torch.random.fork_rng`` so training's random stream is untouched. A policy
that did not change between two evaluations gets exactly the same return, so a curve of
evaluation returns measures the policy, not the luck of its start states; how often a run
evaluates never changes its training.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp


class Episode(NamedTuple):
    total: float  # undiscounted return
    length: int  # steps
    terminated: bool  # ended by the env (a fall, a goal), not by its time limit or max_steps


def evaluate(
    env: EnvBase,
    policy,
    episodes: int,
    seed: int | None = None,
    max_steps: int = 100_000,
    policy_device: torch.device | str | None = None,
) -> float:
    """Mean undiscounted return of ``episodes`` deterministic episodes: ``evaluate_episodes``."""
    return episode_means(evaluate_episodes(env, policy, episodes, seed, max_steps, policy_device))["return"]


def episode_means(played: list[Episode]) -> dict[str, float]:
    """Means over ``played``: the return, the share the env ended (a return alone cannot tell a
    walker that stands still from one that falls), and the length."""
    n = len(played)
    return {
        "return": sum(episode.total for episode in played) / n,
        "ended_early": sum(episode.terminated for episode in played) / n,
        "episode_length": sum(episode.length for episode in played) / n,
    }


@torch.no_grad()
def evaluate_episodes(
    env: EnvBase,
    policy,
    episodes: int,
    seed: int | None = None,
    max_steps: int = 100_000,
    policy_device: torch.device | str | None = None,
) -> list[Episode]:
    """``episodes`` deterministic episodes (each at most ``max_steps``): return, length, and
    whether the env ended each.

    ``policy_device``: where ``policy`` runs, if not the env's device (each step's observation
    goes there, its action comes back).

    ``seed``: re-seed ``env`` and torch with it first (the fixed evaluation protocol above);
    None plays on from wherever the env's generator is.

    A step loop that keeps only the running return, not ``env.rollout``: a rollout keeps every
    step's tensordict until the episode ends, and those small long-lived allocations between the
    actor's large short-lived ones fragment glibc's heap (a 5-episode MountainCar evaluation,
    999 steps each, grew the process to 11 GB).
    """
    if seed is None:
        return _episodes(env, policy, episodes, max_steps, policy_device)
    cuda = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        env.set_seed(seed)
        return _episodes(env, policy, episodes, max_steps, policy_device)


def _episodes(env: EnvBase, policy, episodes: int, max_steps: int, policy_device) -> list[Episode]:
    moves = policy_device is not None and torch.device(policy_device) != torch.device(env.device or "cpu")
    played = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            td = env.reset()
            total, length, terminated = 0.0, 0, False
            while length < max_steps:
                td = policy(td.to(policy_device)).to(env.device) if moves else policy(td)
                td = env.step(td)
                total, length = total + float(td["next", "reward"].sum()), length + 1
                if bool(td["next", "done"].any()):
                    terminated = bool(td["next", "terminated"].any())
                    break
                td = step_mdp(td, exclude_action=True)
            played.append(Episode(total, length, terminated))
    return played
