"""What one env step of training costs in floating-point operations, counted, not timed.

    python -m cbdpi.cost env=Pendulum-v1 critics=4      # one JSON line: GFLOPs per env step

A study's second objective (``conf/search/``) and the compute axis of its Pareto front: a count is
the same on every machine and beside any other job, where milliseconds per env step on a shared
2-core machine vary with what else runs. ``MatmulFlops`` counts the matrix products (forward and
backward) of one update on the eager path (``compile=false``: the compiled path computes the same
products, ``tests/test_reference.py``) and of one acting step, with the per-operator formulas of
``torch.utils.flop_counter`` (its ``FlopCounterMode`` gives the same count for CBDPI, but its module
tracker fails inside TorchRL's losses, which call modules on tensordicts). Element-wise work
(activations, Adam's moments, sampling) is not counted: it is a small share of the products at
the paper's layer widths.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import flop_registry

WARM_FRAMES = 64  # random transitions the buffer holds before the counted update (it samples with replacement)


class MatmulFlops(TorchDispatchMode):
    """Inside ``with MatmulFlops() as count:``, ``count.total`` adds up the FLOPs of every operator
    ``torch.utils.flop_counter`` has a formula for (matrix products and convolutions)."""

    def __init__(self):
        super().__init__()
        self.total = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        formula = flop_registry.get(func._overloadpacket)
        if formula is not None:
            self.total += formula(*args, **kwargs, out_val=out)
        return out


def env_step_flops(cfg: DictConfig) -> dict:
    """FLOPs of one update, of one acting step, and per env step
    (``updates_per_batch`` updates per ``frames_per_batch`` frames, plus one acting step)."""
    from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater

    cfg = OmegaConf.merge(cfg, {"compile": False, "device": "cpu", "precision": "fp32"})
    env = make_env(cfg.env, int(cfg.seed))
    try:
        with torch.random.fork_rng():  # counting draws random numbers: leave the caller's stream alone
            torch.manual_seed(0)
            actor, loss = make_actor_and_loss(cfg, env)
            updater = make_updater(cfg, loss)
            buffer = make_replay_buffer(OmegaConf.merge(cfg, {"replay_buffer": {"capacity": WARM_FRAMES}}))
            rollout = env.rollout(WARM_FRAMES, break_when_any_done=False)
            buffer.extend(rollout.reshape(-1))
            batch = updater.sample(buffer)
            with MatmulFlops() as update_counter:
                updater.update(batch)
            with torch.no_grad(), MatmulFlops() as act_counter:
                actor(env.reset())
    finally:
        env.close()
    update, act = update_counter.total, act_counter.total
    per_step = update * cfg.schedule.updates_per_batch / cfg.collector.frames_per_batch + act
    return {"update_flops": update, "act_flops": act, "env_step_flops": per_step}


def main(argv: Sequence[str] | None = None) -> int:
    from cbdpi.agent import compose_config
    from cbdpi.config import validate_config
    from cbdpi.errors import print_json_line

    overrides = list(sys.argv[1:] if argv is None else argv)

    def report() -> dict:
        cfg = compose_config(overrides)
        validate_config(cfg)  # ranges too: critics=0 would fail inside the count
        counts = env_step_flops(cfg)
        return {**counts, "env_step_gflops": counts["env_step_flops"] / 1e9, "overrides": overrides}

    return print_json_line(report)


if __name__ == "__main__":
    sys.exit(main())
