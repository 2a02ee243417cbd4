"""Time one full-config Continuous BDPI update (paper 4.2 hyper-parameters, BipedalWalker shapes).

Compares, in one run and on the same batch and random draws:
  fast    the training path: stacked ensemble, factorised state parts, torch.compile (default)
  eager   the same code with compile=false
  loop    a straightforward per-critic loop (cbdpi.reference: unstacked, unfactorised)
and the actor's cost per env step (4096 candidates). Prints one JSON line.

    python benchmarks/update_step.py [--critics 16 --batch 512 --repeats 5]
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from cbdpi.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.box import ActionBox
from cbdpi.builders import tune_malloc
from cbdpi.critics import CriticEnsemble
from cbdpi.loss import CBDPILoss
from cbdpi.reference import reference_update
from cbdpi.schedule import CBDPIUpdater
from cbdpi.vae import ConditionalVAE


def build(args, compile):
    torch.manual_seed(0)
    box = ActionBox(-torch.ones(args.action_dim), torch.ones(args.action_dim))
    loss = CBDPILoss(
        DiscriminatorNetwork(args.obs_dim, args.action_dim, [args.hidden]),
        CriticEnsemble(args.critics, args.obs_dim, args.action_dim, [args.hidden], rho=4.0),
        ConditionalVAE(args.obs_dim, box, [args.hidden], latent_dim=8),
        box,
        compile=compile,
    )
    return loss, CBDPIUpdater(loss, batch_size=args.batch, compile=compile)


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * sorted(times)[len(times) // 2]  # median, ms


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--critics", type=int, default=16)
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--obs-dim", type=int, default=24)
    parser.add_argument("--action-dim", type=int, default=4)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--loop-repeats", type=int, default=2)
    args = parser.parse_args()
    tune_malloc()
    nc, n = args.critics, args.batch
    batch = TensorDict(
        {
            "observation": torch.randn(nc, n, args.obs_dim),
            "action": torch.rand(nc, n, args.action_dim) * 2 - 1,
            "next": {
                "observation": torch.randn(nc, n, args.obs_dim),
                "reward": torch.randn(nc, n, 1),
                "terminated": torch.rand(nc, n, 1) < 0.01,
            },
        },
        [nc, n],
    )
    result = {
        "critics": nc,
        "batch": n,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(),
    }

    loss, updater = build(args, compile=True)
    start = time.perf_counter()
    updater.update(batch)
    updater.update(batch)  # both Q^A slots
    result["compile_s"] = round(time.perf_counter() - start, 1)
    result["fast_ms"] = round(timed(lambda: updater.update(batch), args.repeats), 1)

    eager_loss, eager_updater = build(args, compile=False)
    eager_updater.update(batch)
    result["eager_ms"] = round(timed(lambda: eager_updater.update(batch), max(2, args.repeats // 2)), 1)

    noise = eager_loss.draw_noise(nc, n)
    ref_loss = copy.deepcopy(eager_loss)
    result["loop_ms"] = round(timed(lambda: reference_update(ref_loss, batch, noise), args.loop_repeats), 1)

    spec = Bounded(low=-torch.ones(args.action_dim), high=torch.ones(args.action_dim), shape=(args.action_dim,))
    actor = DiscriminatorActor(loss.actor_network, spec, num_candidates=4096)
    obs = TensorDict({"observation": torch.randn(args.obs_dim)}, [])
    actor(obs)
    result["act_ms"] = round(timed(lambda: actor(obs.clone()), 20), 2)

    result["loop_over_fast"] = round(result["loop_ms"] / result["fast_ms"], 2)
    result["loop_over_eager"] = round(result["loop_ms"] / result["eager_ms"], 2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
