"""``AdamFit`` against the library's Adam, on the fits of one full-config update.

Algorithm 1 fits every network for several gradient steps on fixed data. ``AdamFit``
(``cbdpi/algo/fit.py``) makes a gradient step and Adam's update one compiled function. This script times each fit of one update (a critic slot, the actor, the VAE), called with
the data a real update gives it, through:

  adamfit          AdamFit, compiled (the training path: the gradient and the library's
                   functional Adam, ``torch.optim.adam.adam``, in one compiled step)
  handwritten      the same compiled step with Adam's update written out by hand
  compiled_optim   ``loss.backward()`` of a ``torch.compile``d loss and a ``torch.compile``d
                   ``torch.optim.Adam(foreach=True).step()`` (PyTorch's "compiled optimizer" recipe)
  eager_fused      eager ``loss.backward(); torch.optim.Adam(fused=True).step()`` (``OptimizerFit``,
                   what compile=false trains with)
  eager_foreach    the same with ``foreach=True``

Every variant starts from the same parameters and data. Prints one JSON line: the median ms per
fit call (``--steps`` gradient steps) of each variant, and per fit the ratios of the best
``torch.optim.Adam`` variant and of the hand-written update to ``adamfit``.

    python benchmarks/adam_fit.py [--critics 16 --batch 512 --steps 10 --repeats 30 --threads 1]
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import statistics
import time

import torch
from update_step import build

from cbdpi.algo.fit import AdamFit, OptimizerFit
from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.reference import random_batch
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.machine import tune_cpu


class HandWrittenAdamFit(AdamFit):
    """``AdamFit`` with Adam's update written out (Kingma & Ba, 2014, torch.optim.Adam's bias
    correction) instead of the library's ``torch.optim.adam.adam``."""

    def _adam_step(self, params, exp_avg, exp_avg_sq, steps, *data):
        beta1, beta2 = self.betas
        grads, loss = self._grad_and_loss(params, *data)
        for p, m, v, g, step in zip(params, exp_avg, exp_avg_sq, grads, steps, strict=True):
            step.add_(1)
            m.lerp_(g, 1 - beta1)
            v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
            denom = (v / (1 - beta2**step)).sqrt() + self.eps
            p.sub_((self.lr / (1 - beta1**step)) * m / denom)
        return loss


class ForeachOptimFit:
    """``loss_fn(module, *data).backward(); torch.optim.Adam(foreach=True).step()``, the loss and
    the step each compiled or not (the fused eager form is the training path's ``OptimizerFit``)."""

    def __init__(self, module, loss_fn, lr, *, compile: bool):
        self.module, self.loss_fn = module, loss_fn
        self.optim = torch.optim.Adam(module.parameters(), lr=lr, foreach=True)
        self._loss = torch.compile(self._forward, dynamic=False) if compile else self._forward
        self._opt_step = torch.compile(self.optim.step) if compile else self.optim.step

    def _forward(self, *data):
        return self.loss_fn(self.module, *data)

    def __call__(self, *data, steps: int) -> torch.Tensor:
        for _ in range(steps):
            self.optim.zero_grad(set_to_none=True)
            loss = self._loss(*data)
            loss.backward()
            self._opt_step()
        return loss.detach()


def captured_fit_calls(loss: CBDPILoss, updater: CBDPIUpdater, batch) -> dict:
    """Each fit of one update (critic slot 0, the actor, the VAE) with the data it was called with."""
    calls = {}

    def recorder(name, fit):
        def record(*data, steps):
            calls.setdefault(name, (fit, [d.clone() for d in data]))
            return fit(*data, steps=steps)

        return record

    fits = {"critic": updater.critic_fits[0], "actor": updater.actor_fit, "vae": updater.vae_fit}
    saved = (list(updater.critic_fits), updater.actor_fit, updater.vae_fit)
    updater.critic_fits = [recorder("critic", fits["critic"])] * len(updater.critic_fits)
    updater.actor_fit, updater.vae_fit = recorder("actor", fits["actor"]), recorder("vae", fits["vae"])
    updater.update(batch)
    updater.critic_fits, updater.actor_fit, updater.vae_fit = saved
    return calls


def median_ms(fit, data, steps: int, repeats: int) -> float:
    for _ in range(3):  # compile and warm up
        fit(*data, steps=steps)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fit(*data, steps=steps)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--critics", type=int, default=16)
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--obs-dim", type=int, default=24)
    parser.add_argument("--action-dim", type=int, default=4)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    tune_cpu()
    torch.set_num_threads(args.threads)
    loss, updater = build(args, compile=False)  # update_step.py's full-config update
    batch = random_batch(args.critics, args.batch, args.obs_dim, args.action_dim)
    calls = captured_fit_calls(loss, updater, batch)

    variants = {
        "adamfit": lambda m, f, lr: AdamFit(m, f, lr, compile=True),
        "handwritten": lambda m, f, lr: HandWrittenAdamFit(m, f, lr, compile=True),
        "compiled_optim": lambda m, f, lr: ForeachOptimFit(m, f, lr, compile=True),
        "eager_fused": OptimizerFit,  # what compile=false trains with
        "eager_foreach": lambda m, f, lr: ForeachOptimFit(m, f, lr, compile=False),
    }
    results = {}
    for name, (fit, data) in calls.items():
        per_variant = {}
        for variant, make in variants.items():
            module = copy.deepcopy(fit.module)
            torch._dynamo.reset()
            per_variant[variant] = round(median_ms(make(module, fit.loss_fn, 1e-4), data, args.steps, args.repeats), 3)
        library = min(per_variant[k] for k in ("compiled_optim", "eager_fused", "eager_foreach"))
        results[name] = {
            "ms_per_fit": per_variant,
            # > 1: AdamFit is that much faster than the best torch.optim.Adam step
            "best_optim_over_adamfit": round(library / per_variant["adamfit"], 2),
            "handwritten_over_adamfit": round(per_variant["handwritten"] / per_variant["adamfit"], 2),
        }
    print(
        json.dumps(
            {
                "machine": platform.processor() or platform.machine(),
                "threads": args.threads,
                **vars(args),
                "fits": results,
            }
        )
    )


if __name__ == "__main__":
    main()
