"""Deterministic evaluation episodes: the actor's most probable candidate (paper 3.3.2).

Every evaluation of a run plays the same start states with the same random draws: it gets an
eval env of its own, and that env and torch's generator (the discriminator's 4096 candidates) are
seeded with one fixed seed before it, inside ``torch.random.fork_rng`` so training's random
stream is untouched (``evaluate_run_policy``). A policy
that did not change between two evaluations gets exactly the same return, so a curve of
evaluation returns measures the policy, not the luck of its start states; how often a run
evaluates never changes its training.

``python -m cbdpi.evaluation <run dir>`` plays a run's newest checkpoint again on the run's own
evaluation start states and prints one JSON line (the mean return, the share of episodes the env
ended, their length, and every episode).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

# The evaluation env's seed is the run's seed plus this, re-applied before every evaluation: a
# run's evaluations all play the same start states, different from its training episodes'.
EVAL_SEED_OFFSET = 10_000


def evaluation_objective(eval_returns) -> float | None:
    """The value a hyper-parameter study maximises: the mean of a run's evaluation returns, the
    area under its evaluation curve per evaluation. It rewards learning early as well as
    learning well (the sample efficiency the paper claims), and averages over several
    evaluations, which one last evaluation would not. None where nothing was evaluated."""
    values = [value for _, value in eval_returns if value is not None]
    return sum(values) / len(values) if values else None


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


def evaluate_run_policy(cfg, policy, episodes: int, policy_device: torch.device | str | None = None) -> list[Episode]:
    """The evaluation of a run configured by ``cfg``: ``episodes`` deterministic episodes from the
    run's fixed start states, in an eval env built anew for it.

    Anew each time because a simulator can carry state from one episode to the next beyond its
    random generator: gymnasium's BipedalWalker keeps one Box2D world for its life, and the same
    seed and actions played again after two episodes give another trajectory from the first step
    on. A reused eval env made a run's first evaluation, and any evaluation in a fresh process,
    differ from its later ones. Box2D envs also get a new world per episode
    (``env.new_world_per_episode``); an env per evaluation covers simulators not known to need one.
    """
    from cbdpi.builders import make_env
    from cbdpi.checkpoint import rng_state, set_rng_state

    seed = cfg.seed + EVAL_SEED_OFFSET
    training_rng = rng_state()  # an env's constructor may draw from the global generators
    env = make_env(cfg.env, seed, num_envs=1)
    set_rng_state(training_rng)
    try:
        return evaluate_episodes(env, policy, episodes, seed=seed, policy_device=policy_device)
    finally:
        env.close()


def evaluate_run(run_dir: str, episodes: int | None = None, threads: int | None = None) -> dict:
    """Play the newest checkpoint of ``run_dir`` for ``episodes`` (default: the run's
    ``eval.episodes``) deterministic episodes from the run's evaluation start states, on the CPU.
    With the run's episode count, this is the evaluation the run logged at that checkpoint's frame
    (when one fell there)."""
    from cbdpi.agent import restore_agent
    from cbdpi.errors import ConfigError
    from cbdpi.machine import tune_cpu

    if episodes is not None and episodes < 1:
        raise ConfigError(f"--episodes {episodes}: must be at least 1")
    tune_cpu()
    if threads:
        torch.set_num_threads(threads)
    agent, state = restore_agent(run_dir)
    cfg, actor = agent.cfg, agent.actor
    episodes = cfg.eval.episodes if episodes is None else episodes
    played = evaluate_run_policy(cfg, actor, episodes)
    return {
        "run": run_dir,
        "frames": state["frames"],
        "episodes": episodes,
        **episode_means(played),
        "per_episode": [[round(e.total, 3), e.length, e.terminated] for e in played],
    }


def main(argv: Sequence[str] | None = None) -> int:
    from cbdpi.errors import print_json_line

    parser = argparse.ArgumentParser(
        prog="python -m cbdpi.evaluation",
        description="Play a run's newest checkpoint again on the run's evaluation start states; one JSON line.",
    )
    parser.add_argument("run_dirs", nargs="+", help="run directories (train.py's hydra.run.dir)")
    parser.add_argument("--episodes", type=int, default=None, help="default: the run's eval.episodes")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    for run_dir in args.run_dirs:
        if status := print_json_line(lambda run_dir=run_dir: evaluate_run(run_dir, args.episodes, args.threads)):
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
