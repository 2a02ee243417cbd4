"""Continuous BDPI training: ``python train.py env=BipedalWalker-v3 critics=16``.

Wires the builders of ``cbdpi.builders`` together; the algorithm lives in ``cbdpi/``.
``python train.py resume=<run dir>`` continues a run from its last checkpoint.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import shutil
import signal
import sys
import threading
import time

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from cbdpi.builders import (
    make_agent,
    make_collector,
    make_env,
    make_logger,
    make_replay_buffer,
    make_updater,
    resolve_device,
    tune_malloc,
)
from cbdpi.checkpoint import (
    finished_error,
    load_checkpoint,
    rewind_csv_logs,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from cbdpi.config import discard_new_directories
from cbdpi.env_state import env_state, restore_env, restore_rng_only
from cbdpi.errors import ConfigError, NonFiniteLossError
from cbdpi.evaluation import evaluate
from cbdpi.guard import NonFiniteGuard
from cbdpi.progress import ProgressLog
from cbdpi.validation import check_command_line, resume_config, validate_config

log = logging.getLogger("cbdpi")

# Exit status of a run stopped by a signal after it saved a clean checkpoint: EX_TEMPFAIL of
# sysexits.h ("temporary failure, try again": resume it). 0 means finished, 2 a configuration
# error, 130 stopped at once by a second signal without a new checkpoint.
EXIT_STOPPED = 75

# hydra.run.dir of a resumed run is the run's own directory (conf/config.yaml), and Hydra's
# bookkeeping of the resume goes to .hydra/resume-<time>, so the original .hydra/ stays intact.
OmegaConf.register_new_resolver("run_dir", lambda resume, fresh: fresh if resume is None else resume, replace=True)
OmegaConf.register_new_resolver(
    "hydra_subdir", lambda resume, now: ".hydra" if resume is None else f".hydra/resume-{now}", replace=True
)


# The evaluation env's seed, re-applied before every evaluation (cbdpi/evaluation.py): a run's
# evaluations all play the same start states, different from its training episodes'.
EVAL_SEED_OFFSET = 10_000


class StopRequest:
    """Ctrl-C (SIGINT), SIGTERM (``kill``, a cluster's time limit) or SIGUSR2 (what SLURM sends
    submitit jobs ahead of their time limit) asks the run to stop: it finishes the env step and
    update under way, saves a checkpoint, then exits with ``EXIT_STOPPED``, so a checkpoint never
    holds half an update. A second signal stops at once (the last checkpoint is kept)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2)

    def __init__(self):
        self.signal = None
        self._previous = {}

    def __call__(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _collector_state(collector) -> TensorDictBase | None:
    # The carrier is the tensordict the collector steps from; an exact resume puts the replayed
    # env's tensordict there (TorchRL itself starts a new episode on load_state_dict).
    return getattr(collector, "_carrier", None)


def train(cfg: DictConfig, run_dir: str, resume: bool = False) -> dict:
    validate_config(cfg)
    tune_malloc()
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = resolve_device(cfg.device)

    env = make_env(cfg.env, cfg.seed)
    eval_env = make_env(cfg.env, cfg.seed + EVAL_SEED_OFFSET, num_envs=1)
    actor, loss = make_agent(cfg, env, device)
    updater = make_updater(cfg, loss)
    replay_buffer = make_replay_buffer(cfg, run_dir, env)
    progress = {"frames": 0, "last_log": 0, "last_return": float("nan"), "last_eval": float("nan")}
    progress.update(eval_returns=[], seconds=0.0, wandb_id=None)
    saved = None
    if resume:
        if cfg.replay_buffer.memmap:  # the killed run's live buffer files: the checkpoint's copy wins
            shutil.rmtree(os.path.join(run_dir, "replay_buffer"), ignore_errors=True)
        saved = load_checkpoint(run_dir, replay_buffer)
        if saved["frames"] >= cfg.collector.total_frames:
            raise finished_error(run_dir, saved["frames"], cfg.collector.total_frames)
        loss.load_state_dict(saved["loss"])
        updater.load_state_dict(saved["updater"])
        progress.update(saved["progress"])
    collector = make_collector(cfg, env, actor, progress["frames"], device)
    if saved is not None:
        _restore_envs(collector, env, eval_env, saved)
        rewind_csv_logs(os.path.join(run_dir, cfg.logger.exp_name), saved["frames"])
    logger = make_logger(cfg, run_dir, progress["wandb_id"])
    if cfg.logger.backend == "wandb":
        progress["wandb_id"] = logger.experiment.id
    if saved is not None:
        set_rng_state(saved["rng"])  # last: building everything above drew random numbers
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)
    compiled = bool(getattr(loss, "compiled", False))
    log.info(
        "%s %s: env %s, algo %s, %s, device %s, precision %s, compile %s, frames %d/%d",
        "resuming" if resume else "starting",
        run_dir,
        cfg.env.name,
        cfg.algo,
        f"{cfg.sac.num_qvalue_nets} Q-networks" if cfg.algo == "sac" else f"{cfg.critics} critics",
        device,
        cfg.precision,
        "on" if compiled else "off",
        progress["frames"],
        cfg.collector.total_frames,
    )

    saved_at_frame = None  # the frame of the newest checkpoint this process wrote

    def checkpoint(learning_state=None):
        nonlocal saved_at_frame
        saved_at_frame = progress["frames"]
        state = learning_state or {"loss": loss.state_dict(), "updater": updater.state_dict(), "rng": rng_state()}
        progress["seconds"] = seconds_before + time.perf_counter() - start
        return save_checkpoint(
            run_dir,
            {
                **state,
                "frames": progress["frames"],
                "progress": dict(progress),
                "env": env_state(env),
                "eval_env": env_state(eval_env),
            },
            replay_buffer,
        )

    guard, stop = NonFiniteGuard(), StopRequest()
    frames, first_frames, interrupted, failure = progress["frames"], progress["frames"], False, None
    start, seconds_before = time.perf_counter(), progress["seconds"]
    pbar = tqdm(total=cfg.collector.total_frames, initial=frames, desc="frames", dynamic_ncols=True, disable=None)
    lines = ProgressLog(cfg.collector.total_frames, frames, cfg.logger.log_interval, seconds_before)
    try:
        with stop, logging_redirect_tqdm():  # log lines print above the bar, not through it
            for data in collector:
                data = data.reshape(-1)
                replay_buffer.extend(data)
                frames += data.numel()
                progress["frames"] = frames
                pbar.update(data.numel())

                metrics = {}
                done = data["next", "done"].squeeze(-1)
                if done.any():
                    progress["last_return"] = data["next", "episode_reward"][done].mean().item()
                    metrics["train/episode_return"] = progress["last_return"]
                learning = frames >= cfg.collector.init_random_frames and len(replay_buffer) >= updater.batch_size
                if learning:
                    lines.first_update_starts(frames, compiled)
                    for _ in range(cfg.schedule.updates_per_batch):
                        guard.remember({"loss": loss.state_dict(), "updater": updater.state_dict(), "rng": rng_state()})
                        update_metrics = updater.update(updater.sample(replay_buffer))
                        guard.check(loss, updater.num_updates)
                    lines.first_update_ends()
                    if cfg.collector.num_collectors > 1:
                        collector.update_policy_weights_()
                elapsed = time.perf_counter() - start
                if learning and frames - progress["last_log"] >= cfg.logger.log_interval:
                    metrics.update({f"train/{k}": v.item() for k, v in update_metrics.items()})
                    metrics.update(
                        {
                            "train/updates": updater.num_updates,
                            "perf/env_steps_per_s": (frames - first_frames) / elapsed,
                            "perf/updates_per_s": updater.num_updates / (seconds_before + elapsed),
                        }
                    )
                    progress["last_log"] = frames
                if cfg.eval.interval and frames % cfg.eval.interval < data.numel():
                    progress["last_eval"] = _evaluate(cfg, eval_env, actor)
                    metrics["eval/return"] = progress["last_eval"]
                    progress["eval_returns"].append([frames, progress["last_eval"]])
                if logger is not None:
                    for key, value in metrics.items():
                        logger.log_scalar(key, value, step=frames)
                if cfg.checkpoint.interval and frames % cfg.checkpoint.interval < data.numel():
                    checkpoint()
                pbar.set_postfix(
                    ret=f"{progress['last_return']:.1f}",
                    eval=f"{progress['last_eval']:.1f}",
                    sps=f"{(frames - first_frames) / elapsed:.2f}",
                    ups=f"{updater.num_updates / (seconds_before + elapsed):.2f}",
                )
                lines.step(frames, updater.num_updates, progress["last_return"], progress["last_eval"])
                if stop.signal is not None:
                    interrupted = True
                    print(f"cbdpi: interrupted at frame {frames}: saving a checkpoint", file=sys.stderr)
                    break
    except KeyboardInterrupt:  # a second signal: stop now, mid-update, keeping the last checkpoint
        print(f"cbdpi: stopped at frame {frames} without a new checkpoint; the last one is kept", file=sys.stderr)
        _close(logger)
        raise
    except NonFiniteLossError as err:
        failure = err
    except Exception:
        if stop.signal is None:
            raise
        # Ctrl-C reaches the whole process group: it also kills the C++ compiler torch.compile
        # runs during the first updates, which fails that update. Stop as a second signal would.
        print(f"cbdpi: interrupted at frame {frames} while compiling: no new checkpoint", file=sys.stderr)
        _close(logger)
        raise KeyboardInterrupt from None
    finally:
        pbar.close()
        collector.shutdown()
    if failure is not None:
        # the state from before the update that produced the NaN/inf, so nothing good is lost
        folder = checkpoint(guard.last_good)
        _close(logger)
        raise NonFiniteLossError(f"{failure}; the last good state is saved in {folder}")
    evaluated = progress["eval_returns"] and progress["eval_returns"][-1][0] == frames
    final_eval = bool(cfg.eval.interval and frames and not evaluated and not interrupted)
    if final_eval:
        progress["last_eval"] = _evaluate(cfg, eval_env, actor)
        progress["eval_returns"].append([frames, progress["last_eval"]])
        if logger is not None:
            logger.log_scalar("eval/return", progress["last_eval"], step=frames)
    if final_eval or saved_at_frame != frames:  # not twice for one state (e.g. stopped right after one)
        checkpoint()
    last_eval, last_return = progress["last_eval"], progress["last_return"]
    summary = {
        "eval_returns": progress["eval_returns"],
        "interrupted": interrupted,
        "frames": frames,
        "updates": updater.num_updates,
        "seconds": progress["seconds"],
        # None, not NaN, where nothing was measured: summary.json stays strict JSON
        "last_eval_return": None if math.isnan(last_eval) else last_eval,
        "last_train_return": None if math.isnan(last_return) else last_return,
    }
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f)
    _close(logger)
    if interrupted:
        log.info(
            "stopped by %s at frame %d with a checkpoint (exit status %d); continue with: python train.py resume=%s",
            signal.Signals(stop.signal).name,
            frames,
            EXIT_STOPPED,
            run_dir,
        )
    else:
        log.info(
            "finished: %d frames, %d updates, %.0f s; last evaluation return %.1f",
            frames,
            updater.num_updates,
            progress["seconds"],
            last_eval,
        )
    return summary


def _close(logger) -> None:
    # wandb keeps one run per process until finished: the next job of a sweep needs its own
    if logger is not None and hasattr(logger.experiment, "finish"):
        logger.experiment.finish()


def _evaluate(cfg, eval_env, actor) -> float:
    return evaluate(eval_env, actor, cfg.eval.episodes, seed=cfg.seed + EVAL_SEED_OFFSET)


def _restore_envs(collector, env, eval_env, saved: dict) -> None:
    carrier = _collector_state(collector)
    if saved["env"] is not None and carrier is not None:
        carrier.update(restore_env(env, saved["env"]))
    else:
        print("cbdpi: warning: this env cannot be restored mid-episode; resuming with a new episode", file=sys.stderr)
    if saved["eval_env"] is not None:
        restore_rng_only(eval_env, saved["eval_env"])


CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    resuming = cfg.resume is not None
    try:
        if resuming:
            run_dir = os.path.abspath(cfg.resume)
            cfg = resume_config(cfg, run_dir, hydra_cfg.overrides.task)
        else:
            run_dir = hydra_cfg.runtime.output_dir
            if hydra_cfg.mode == RunMode.MULTIRUN and cfg.logger.wandb.group is None:
                cfg.logger.wandb.group = hydra_cfg.sweep.dir  # jobs of one sweep, grouped in wandb
        summary = train(cfg, run_dir, resume=resuming)
    except (ConfigError, NonFiniteLossError) as err:
        if isinstance(err, ConfigError):  # found while building (the env, memory): leave no directory
            discard_new_directories(hydra_cfg.runtime.output_dir, f"{hydra_cfg.job.name}.log")
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
    if summary["interrupted"]:
        sys.exit(EXIT_STOPPED)
    return summary["last_eval_return"]  # the value a Hydra sweeper would optimise


if __name__ == "__main__":
    try:  # what can be checked without building anything, before Hydra creates a directory
        check_command_line(sys.argv[1:], CONFIG_DIR)
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    main()
