"""Time one full-config Continuous BDPI update (paper 4.2 hyper-parameters, BipedalWalker shapes).

Compares, in one run and on the same batch and random draws:
  fast       the training path: stacked ensemble, factorised state parts, torch.compile, at
             ``--precision`` (default bf16 where the machine has bf16 units)
  fast_fp32  the same path in fp32 (when --precision is bf16)
  eager      the fp32 code with compile=false
  loop       a straightforward fp32 per-critic loop (cbdpi.algo.reference: unstacked, unfactorised)
and the actor's cost per env step (4096 candidates); then the cost of one env step (update +
acting + sampling the batch), the fast path's ms per part of Algorithm 1 (torch.profiler over
the update's ``record_function`` labels), a hand count of the update's FLOPs against this
machine's fp32 and bf16 matmul peaks (a large ``torch.mm``, measured in the same run), the peak
memory, and one update of the SAC baseline (the paper's: 2x256, batch 256) for context. Prints
one JSON line.

    python benchmarks/update_step.py [--critics 16 --batch 512 --repeats 5 --precision bf16]
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import platform
import resource
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.config import Precision
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss, draw_noise
from cbdpi.algo.reference import random_batch, reference_update
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.algo.vae import ConditionalVAE
from cbdpi.machine import bf16_supported, resolve_precision, tune_malloc


def build(args, compile, precision="fp32"):
    torch.manual_seed(0)
    box = ActionBox(-torch.ones(args.action_dim), torch.ones(args.action_dim))
    loss = CBDPILoss(
        DiscriminatorNetwork(args.obs_dim, args.action_dim, [args.hidden]),
        CriticEnsemble(args.critics, args.obs_dim, args.action_dim, [args.hidden], rho=4.0),
        ConditionalVAE(args.obs_dim, box, [args.hidden], latent_dim=8),
        box,
        compile=compile,
    )
    return loss, CBDPIUpdater(loss, batch_size=args.batch, compile=compile, precision=precision)


def update_flops(nc, n, obs, act, hidden, latent=8, greedy=200, vae_samples=50, steps=10) -> dict:
    """FLOPs of one update as the fast path computes it (2 per multiply-add, a backward pass = 2
    forward passes, one hidden layer, biases and element-wise ops ignored).

    A dueling critic on K actions of one state: the state halves (V's layer and the Ã stream's
    state half) once, then per action the action half and the output. Fits evaluate every pair
    in full (no state sharing) forward and backward.
    """
    h = hidden

    def q_on_actions(k):  # one Q network, one state, k actions
        return 2 * (2 * obs * h) + 2 * h + k * (2 * act * h + 2 * h)

    q_pair = 2 * obs * h + 2 * h + 2 * (obs + act) * h + 2 * h  # V + Ã on one (s, a)
    pi_pair = 2 * (obs + act) * h + 2 * h
    encoder = 2 * (obs + act) * h + 2 * h * 2 * latent
    decoder_state, decoder_sample = 2 * obs * h, 2 * latent * h + 2 * h * act
    states = nc * n
    flops = {
        "vae_fit": steps * 3 * n * (encoder + decoder_state + decoder_sample),
        # V(s'): 50 decoded actions, min(Q^A, Q^B) on them; Q^A on (s, a) and (s, uniform)
        "targets": states * (decoder_state + vae_samples * decoder_sample + 2 * q_on_actions(vae_samples))
        + states * q_on_actions(2),
        "critic_fits": nc * steps * 3 * 2 * n * q_pair,
        "greedy": states * 2 * q_on_actions(greedy),
        "actor_targets_and_fits": nc * (2 * n * pi_pair + steps * 3 * 2 * n * pi_pair),
    }
    flops["total"] = sum(flops.values())
    return flops


def matmul_peak_gflops(size=2048, repeats=5, dtype=torch.float32) -> float:
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    torch.mm(a, b)
    ms = timed(lambda: torch.mm(a, b), repeats)
    return 2 * size**3 / (ms / 1000) / 1e9


def sac_update_ms(repeats) -> float:
    """One update of the SAC baseline (cbdpi.baselines.sac, the paper's settings) on BipedalWalker shapes."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from cbdpi.builders import make_actor_and_loss, make_env, make_updater

    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose("config", overrides=["env=BipedalWalker-v3", "algo=sac"])
    env = make_env(cfg.env, 0)
    actor, loss = make_actor_and_loss(cfg, env)
    updater = make_updater(cfg, loss)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    buffer.extend(env.rollout(1000, break_when_any_done=False))
    updater.update(updater.sample(buffer))
    return timed(lambda: updater.update(updater.sample(buffer)), repeats)


PARTS = ("noise", "vae_fit", "critic_targets", "critic_fits", "greedy", "actor_fits")


def part_ms(updater, batch, repeats) -> dict:
    """ms per update of each labelled part of ``CBDPIUpdater.update`` (``record_function``)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(repeats):
            updater.update(batch)
    totals = {e.key: e.cpu_time_total for e in prof.key_averages() if e.key.startswith("cbdpi.")}
    return {part: round(totals.get(f"cbdpi.{part}", 0.0) / 1000 / repeats, 1) for part in PARTS}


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
    parser.add_argument(
        "--precision", choices=[p.value for p in Precision], default=None, help="default: bf16 where supported"
    )
    args = parser.parse_args()
    precision = resolve_precision(args.precision or ("bf16" if bf16_supported(torch.device("cpu")) else "fp32"))
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # stdout is the JSON line only
    tune_malloc()
    nc, n = args.critics, args.batch
    batch = random_batch(nc, n, args.obs_dim, args.action_dim, terminated=0.01)
    result = {
        "critics": nc,
        "batch": n,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(),
        "precision": precision,
    }

    loss, updater = build(args, compile=True, precision=precision)
    start = time.perf_counter()
    updater.update(batch)
    updater.update(batch)  # both Q^A slots
    result["compile_s"] = round(time.perf_counter() - start, 1)
    result["fast_ms"] = round(timed(lambda: updater.update(batch), args.repeats), 1)
    result["peak_rss_mb_fast"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    result["fast_part_ms"] = part_ms(updater, batch, args.repeats)
    if precision != "fp32":
        _, fp32_updater = build(args, compile=True)
        fp32_updater.update(batch)
        fp32_updater.update(batch)
        result["fast_fp32_ms"] = round(timed(lambda: fp32_updater.update(batch), args.repeats), 1)

    eager_loss, eager_updater = build(args, compile=False)
    eager_updater.update(batch)
    result["eager_ms"] = round(timed(lambda: eager_updater.update(batch), max(2, args.repeats // 2)), 1)

    noise = draw_noise(eager_loss, nc, n)
    ref_loss = copy.deepcopy(eager_loss)
    result["loop_ms"] = round(timed(lambda: reference_update(ref_loss, batch, noise), args.loop_repeats), 1)

    spec = Bounded(low=-torch.ones(args.action_dim), high=torch.ones(args.action_dim), shape=(args.action_dim,))
    actor = DiscriminatorActor(loss.actor_network, spec, num_candidates=4096)
    obs = TensorDict({"observation": torch.randn(args.obs_dim)}, [])
    actor(obs)
    result["act_ms"] = round(timed(lambda: actor(obs.clone()), 20), 2)

    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))
    buffer.extend(batch.reshape(-1).expand(12, nc * n).reshape(-1)[:100_000].clone())
    result["sample_ms"] = round(timed(lambda: updater.sample(buffer), args.repeats), 2)
    overhead = result["act_ms"] + result["sample_ms"]
    result["env_step_fast_ms"] = round(result["fast_ms"] + overhead, 1)
    result["env_step_loop_ms"] = round(result["loop_ms"] + overhead, 1)
    result["loop_over_fast"] = round(result["env_step_loop_ms"] / result["env_step_fast_ms"], 2)
    result["loop_over_eager"] = round(result["loop_ms"] / result["eager_ms"], 2)

    flops = update_flops(nc, n, args.obs_dim, args.action_dim, args.hidden)
    result["update_gflop"] = round(flops["total"] / 1e9, 2)
    result["gflop_by_part"] = {k: round(v / 1e9, 2) for k, v in flops.items() if k != "total"}
    result["matmul_peak_gflops"] = round(matmul_peak_gflops(), 1)
    result["matmul_peak_bf16_gflops"] = round(matmul_peak_gflops(dtype=torch.bfloat16), 1)
    result["fast_gflops"] = round(flops["total"] / (result["fast_ms"] / 1000) / 1e9, 1)
    result["fraction_of_peak"] = round(result["fast_gflops"] / result["matmul_peak_gflops"], 3)
    result["fraction_of_bf16_peak"] = round(result["fast_gflops"] / result["matmul_peak_bf16_gflops"], 3)
    result["ms_at_peak"] = round(flops["total"] / (result["matmul_peak_gflops"] * 1e9) * 1000, 1)
    result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    result["sac_update_ms"] = round(sac_update_ms(args.repeats * 4), 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
