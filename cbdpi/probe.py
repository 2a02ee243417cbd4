"""What a short probe of uniform-random steps tells about an env: its sizes, the scale of its
per-step rewards, the rewards that end episodes, how long episodes last and how they end.

    python -m cbdpi.probe env=Pendulum-v1                  # one JSON line
    python -m cbdpi.probe env.name=Hopper-v5 --steps 5000  # any env train.py builds

These are the quantities a rule for a new env can be written in (docs/results.md): what a user
knows or measures in seconds before training, the same way on every env. The probe plays the
warm-up's policy (uniform actions, ``collector.init_random_frames``), so what it sees is what
CBDPI's first updates see.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import torch
from omegaconf import DictConfig

PROBE_STEPS = 2000


def probe_env(cfg: DictConfig, steps: int = PROBE_STEPS, seed: int = 0) -> dict:
    """Statistics of ``steps`` uniform-random steps of ``cfg.env`` (seeded by ``seed``)."""
    from cbdpi.builders import make_env

    env = make_env(cfg.env, seed)
    try:
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            rollout = env.rollout(steps, break_when_any_done=False)  # no policy: uniform actions
    finally:
        env.close()
    nxt = rollout["next"]
    reward = nxt["reward"].reshape(-1).double()
    done = nxt["done"].reshape(-1)
    terminated = nxt["terminated"].reshape(-1)
    ended = done.nonzero().squeeze(-1)
    q = torch.tensor([0.05, 0.5, 0.95], dtype=torch.float64)
    # the rewards of steps that did not end an episode: the scale the dueling head has to rank
    inner = reward[~done] if (~done).any() else reward
    low, median, high = torch.quantile(inner, q).tolist()
    lengths = nxt["step_count"].reshape(-1)[ended].double()
    return {
        "env": cfg.env.name,
        "steps": steps,
        "observation_dim": int(rollout["observation"].shape[-1]),
        "action_dim": int(rollout["action"].shape[-1]),
        "reward_p05": low,
        "reward_median": median,
        "reward_p95": high,
        "reward_spread": high - low,  # p95 - p5 of the per-step rewards that end no episode
        "reward_min": reward.min().item(),
        "reward_max": reward.max().item(),
        "episodes_ended": int(done.sum()),
        "terminated_share": terminated[ended].double().mean().item() if len(ended) else 0.0,
        "terminal_rewards": sorted({round(r, 3) for r in reward[terminated].tolist()})[:10],
        "episode_length_median": lengths.median().item() if len(ended) else None,
        "time_limit": cfg.env.get("max_episode_steps") or _registered_time_limit(cfg.env.name),
    }


def _registered_time_limit(name: str) -> int | None:
    """The time limit Gymnasium registers for ``name`` (None for an env it does not know)."""
    import gymnasium

    try:
        return gymnasium.spec(name).max_episode_steps
    except gymnasium.error.Error:
        return None


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from cbdpi.agent import compose_config
    from cbdpi.errors import print_json_line

    parser = argparse.ArgumentParser(prog="python -m cbdpi.probe", description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="train.py settings (env=..., env.name=...)")
    parser.add_argument("--steps", type=int, default=PROBE_STEPS)
    args = parser.parse_args(argv)
    if args.steps < 1:
        print(f"cbdpi: error: --steps={args.steps}: must be >= 1", file=sys.stderr)
        return 2
    return print_json_line(lambda: probe_env(compose_config(args.overrides), args.steps))


if __name__ == "__main__":
    sys.exit(main())
