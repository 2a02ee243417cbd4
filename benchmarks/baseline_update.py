"""Milliseconds per gradient step of each baseline on an env's shapes, eager and compiled: one
JSON line per (algo, compile). The budget of a learning run is about this times its gradient
steps (one per env step after the warm-up for the BipedalWalker configurations).

    python benchmarks/baseline_update.py --env BipedalWalker-v3 --algos tqc,td3 --steps 200 --threads 1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from cbdpi.agent import compose_config  # noqa: E402
from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater  # noqa: E402
from cbdpi.machine import tune_cpu  # noqa: E402


def step_ms(algo: str, env_name: str, compile: bool, steps: int, overrides=()) -> dict:
    cfg = compose_config([f"env={env_name}", f"algo={algo}", f"compile={str(compile).lower()}", *overrides])
    env = make_env(cfg.env, 0)
    actor, loss = make_actor_and_loss(cfg, env)
    updater = make_updater(cfg, loss)
    buffer = make_replay_buffer(cfg)
    buffer.extend(env.rollout(2 * cfg.replay_buffer.batch_size, break_when_any_done=False))
    start = time.perf_counter()
    for _ in range(10):  # warm-up: compilation, and every phase of a delayed schedule
        updater.update(updater.sample(buffer))
    warm = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(steps):
        updater.update(updater.sample(buffer))
    ms = (time.perf_counter() - start) / steps * 1e3
    return {"algo": algo, "env": env_name, "compile": compile, "ms_per_step": round(ms, 2), "warmup_s": round(warm, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="BipedalWalker-v3")
    parser.add_argument("--algos", default="sac,sac_zoo,tqc,td3,crossq")
    parser.add_argument("--compile", default="false,true")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    tune_cpu()
    if args.threads:
        torch.set_num_threads(args.threads)
    for algo in args.algos.split(","):
        for compile in (c == "true" for c in args.compile.split(",")):
            print(json.dumps(step_ms(algo, args.env, compile, args.steps, args.overrides)), flush=True)


if __name__ == "__main__":
    main()
