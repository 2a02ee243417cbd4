"""Continuous BDPI training: ``python train.py env=BipedalWalker-v3 critics=16``.

Wires the builders of ``cbdpi.builders`` together; the algorithm lives in ``cbdpi/``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from cbdpi.builders import (
    make_agent,
    make_collector,
    make_env,
    make_logger,
    make_replay_buffer,
    make_updater,
    tune_malloc,
)
from cbdpi.checkpoint import save_checkpoint
from cbdpi.errors import ConfigError, validate_config
from cbdpi.evaluation import evaluate
from cbdpi.schedule import NonFiniteLossError


def _stop_on_sigterm(signum, frame):
    # A cluster scheduler or `kill` ends the run the way Ctrl-C does: checkpoint, then exit.
    raise KeyboardInterrupt


def train(cfg: DictConfig, run_dir: str) -> dict:
    validate_config(cfg)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop_on_sigterm)
    tune_malloc()
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)

    env = make_env(cfg.env, cfg.seed)
    eval_env = make_env(cfg.env, cfg.seed + 10_000)
    actor, loss = make_agent(cfg, env)
    updater = make_updater(cfg, loss)
    replay_buffer = make_replay_buffer(cfg, run_dir)
    collector = make_collector(cfg, env, actor)
    logger = make_logger(cfg, run_dir)
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)

    frames, last_return, last_eval, summary = 0, float("nan"), float("nan"), {}
    start, last_log, interrupted = time.perf_counter(), 0, False
    pbar = tqdm(total=cfg.collector.total_frames, desc="frames", dynamic_ncols=True, disable=None)
    try:
        for data in collector:
            data = data.reshape(-1)
            replay_buffer.extend(data)
            frames += data.numel()
            pbar.update(data.numel())

            metrics = {}
            done = data["next", "done"].squeeze(-1)
            if done.any():
                last_return = data["next", "episode_reward"][done].mean().item()
                metrics["train/episode_return"] = last_return
            learning = frames >= cfg.collector.init_random_frames and len(replay_buffer) >= updater.batch_size
            if learning:
                for _ in range(cfg.schedule.updates_per_batch):
                    update_metrics = updater.update(updater.sample(replay_buffer))
            if learning and frames - last_log >= cfg.logger.log_interval:
                elapsed = time.perf_counter() - start
                metrics.update({f"train/{k}": v.item() for k, v in update_metrics.items()})
                metrics.update(
                    {
                        "train/updates": updater.num_updates,
                        "perf/env_steps_per_s": frames / elapsed,
                        "perf/updates_per_s": updater.num_updates / elapsed,
                    }
                )
                last_log = frames
            if cfg.eval.interval and frames % cfg.eval.interval < data.numel():
                last_eval = evaluate(eval_env, actor, cfg.eval.episodes)
                metrics["eval/return"] = last_eval
                summary.setdefault("eval_returns", []).append([frames, last_eval])
            if logger is not None:
                for key, value in metrics.items():
                    logger.log_scalar(key, value, step=frames)
            if cfg.checkpoint.interval and frames % cfg.checkpoint.interval < data.numel():
                save_checkpoint(run_dir, loss, updater, frames)
            pbar.set_postfix(
                ret=f"{last_return:.1f}", eval=f"{last_eval:.1f}", sps=f"{frames / (time.perf_counter() - start):.1f}"
            )
    except KeyboardInterrupt:
        interrupted = True
        print(f"cbdpi: interrupted at frame {frames}: saving a checkpoint", file=sys.stderr)
    finally:
        pbar.close()
        collector.shutdown()
    evaluated = summary.get("eval_returns", [[None]])[-1][0] == frames
    if cfg.eval.interval and frames and not evaluated and not interrupted:
        last_eval = evaluate(eval_env, actor, cfg.eval.episodes)
        summary.setdefault("eval_returns", []).append([frames, last_eval])
        if logger is not None:
            logger.log_scalar("eval/return", last_eval, step=frames)
    save_checkpoint(run_dir, loss, updater, frames)
    summary.update(
        interrupted=interrupted,
        frames=frames,
        updates=updater.num_updates,
        seconds=time.perf_counter() - start,
        # None, not NaN, where nothing was measured: summary.json stays strict JSON
        last_eval_return=None if math.isnan(last_eval) else last_eval,
        last_train_return=None if math.isnan(last_return) else last_return,
    )
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f)
    return summary


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        summary = train(cfg, run_dir)
    except (ConfigError, NonFiniteLossError) as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    return summary["last_eval_return"]  # the value a Hydra sweeper would optimise


if __name__ == "__main__":
    main()
