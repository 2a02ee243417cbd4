"""One training run: ``Run(cfg, run_dir, resume)`` builds it (fresh, or restored from its last
checkpoint), ``run()`` feeds the collector's batches to ``step`` until the frame budget or a stop
signal, and ``finish()`` evaluates, checkpoints and writes ``summary.json``. ``train.py`` is the
Hydra wiring around it; the algorithm itself is the updater's (``cbdpi/algo/updater.py``)."""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from cbdpi.algo.choices import BASELINE_SECTIONS
from cbdpi.builders import (
    make_agent,
    make_collector,
    make_env,
    make_logger,
    make_replay_buffer,
    make_updater,
    resolve_device,
)
from cbdpi.checkpoint import load_checkpoint, rewind_csv_logs, rng_state, save_checkpoint, set_rng_state
from cbdpi.env_state import env_state, restore_env
from cbdpi.errors import NonFiniteLossError
from cbdpi.evaluation import episode_means, evaluate_run_policy
from cbdpi.guard import NonFiniteGuard
from cbdpi.machine import seed_everything, tune_cpu
from cbdpi.progress import ProgressLog
from cbdpi.run_dir import evaluation_objective, finished_error, run_lock
from cbdpi.validation import validate_config

log = logging.getLogger("cbdpi")

# Exit status of a run stopped by a signal after it saved a clean checkpoint: EX_TEMPFAIL of
# sysexits.h ("temporary failure, try again": resume it). 0 means finished, 2 a configuration
# error, 130 stopped at once by a second signal without a new checkpoint.
EXIT_STOPPED = 75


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


def code_version() -> str | None:
    """The git commit of the cbdpi code this process runs, with ``+dirty`` where tracked files
    differ from it; None where cbdpi is not run from a git checkout (e.g. installed from a wheel)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.exists(os.path.join(root, ".git")):  # a directory or, in a worktree, a file
        return None
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}  # GIT_DIR would name another repository

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=10, env=env)

    try:
        commit, status = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.TimeoutExpired):  # no git on this machine
        return None
    if commit.returncode != 0 or status.returncode != 0:
        return None
    return commit.stdout.strip() + ("+dirty" if status.stdout.strip() else "")


def train(cfg: DictConfig, run_dir: str, resume: bool = False) -> dict:
    """Build the run, train it to ``collector.total_frames`` (or a stop signal); its summary."""
    with run_lock(run_dir, f"resume={run_dir!r}" if resume else f"hydra.run.dir={run_dir!r}"):
        return Run(cfg, run_dir, resume).run()


class Run:
    """A run's parts (envs, agent, updater, buffer, collector, logger) and its progress counters."""

    def __init__(self, cfg: DictConfig, run_dir: str, resume: bool = False):
        validate_config(cfg)
        self.cfg, self.run_dir, self.resuming = cfg, run_dir, resume
        tune_cpu()
        seed_everything(cfg.seed, cfg.threads)
        self.device = resolve_device(cfg.device)
        self.env = make_env(cfg.env, cfg.seed)
        self.actor, self.loss = make_agent(cfg, self.env, self.device)
        self.updater = make_updater(cfg, self.loss)
        self.replay_buffer = make_replay_buffer(cfg, run_dir, self.env, self.device)
        self.progress = {"frames": 0, "last_log": 0, "last_return": float("nan"), "last_eval": float("nan")}
        self.progress.update(eval_returns=[], seconds=0.0, wandb_id=None)
        saved = self._restore() if resume else None
        self.collector = make_collector(cfg, self.env, self.actor, self.progress["frames"], self.device)
        if saved is not None:
            self._restore_envs(saved)
            rewind_csv_logs(os.path.join(run_dir, cfg.logger.exp_name), saved["frames"])
        self.logger = make_logger(cfg, run_dir, self.progress["wandb_id"])
        if cfg.logger.backend == "wandb":
            self.progress["wandb_id"] = self.logger.experiment.id
        if saved is not None:
            set_rng_state(saved["rng"])  # last: building everything above drew random numbers
        OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)
        self.compiled = bool(getattr(self.loss, "compiled", getattr(self.updater, "compiled", False)))
        self.guard, self.stop = NonFiniteGuard(), StopRequest()
        self.saved_at_frame = None  # the frame of the newest checkpoint this process wrote
        self.interrupted = False
        self.seconds_before = self.progress["seconds"]
        self.update_metrics = {}
        self.start_clock()  # again in run(): the clock of this process's training
        self.code_version = code_version()
        log.info(
            "%s %s: env %s, algo %s, %s, device %s, precision %s, compile %s, frames %d/%d, code %s",
            "resuming" if resume else "starting",
            run_dir,
            cfg.env.name,
            cfg.algo,
            f"{cfg.critics} critics"
            if cfg.algo == "cbdpi"
            else f"{cfg[BASELINE_SECTIONS[cfg.algo]].num_qvalue_nets} Q-networks",
            self.device,
            cfg.precision,
            "on" if self.compiled else "off",
            self.progress["frames"],
            cfg.collector.total_frames,
            self.code_version or "(not a git checkout)",
        )

    def _restore(self) -> dict:
        cfg, run_dir = self.cfg, self.run_dir
        if cfg.replay_buffer.memmap:  # the killed run's live buffer files: the checkpoint's copy wins
            shutil.rmtree(os.path.join(run_dir, "replay_buffer"), ignore_errors=True)
        saved = load_checkpoint(run_dir, self.replay_buffer)
        if saved["frames"] >= cfg.collector.total_frames:
            raise finished_error(run_dir, saved["frames"], cfg.collector.total_frames)
        self.loss.load_state_dict(saved["loss"])
        self.updater.load_state_dict(saved["updater"])
        self.progress.update(saved["progress"])
        return saved

    def _restore_envs(self, saved: dict) -> None:
        # The collector's carrier is the tensordict it steps from; an exact resume puts the
        # replayed env's tensordict there (TorchRL itself starts a new episode on load_state_dict).
        carrier = getattr(self.collector, "_carrier", None)
        if saved["env"] is not None and carrier is not None:
            carrier.update(restore_env(self.env, saved["env"]))
        else:
            print(
                "cbdpi: warning: this env cannot be restored mid-episode; resuming with a new episode", file=sys.stderr
            )

    def start_clock(self) -> None:
        """Time this process's training (``perf/env_steps_per_s``) and its progress lines from now
        and the current frame on."""
        cfg = self.cfg
        self.start, self.first_frames = time.perf_counter(), self.progress["frames"]
        self.lines = ProgressLog(
            cfg.collector.total_frames, self.first_frames, cfg.logger.log_interval, self.seconds_before
        )

    def learning_state(self) -> dict:
        return {"loss": self.loss.state_dict(), "updater": self.updater.state_dict(), "rng": rng_state()}

    def checkpoint(self, learning_state: dict | None = None) -> str:
        """Save the run at its current frame (``learning_state``: default the live one); its folder."""
        self.saved_at_frame = self.progress["frames"]
        self.progress["seconds"] = self.seconds_before + time.perf_counter() - self.start
        state = {
            **(learning_state or self.learning_state()),
            "frames": self.progress["frames"],
            "progress": dict(self.progress),
            "env": env_state(self.env),
        }
        return save_checkpoint(self.run_dir, state, self.replay_buffer)

    def evaluate(self) -> dict:
        """One evaluation (the fixed protocol of ``cbdpi.evaluation``); returns its scalars."""
        means = episode_means(evaluate_run_policy(self.cfg, self.actor, self.cfg.eval.episodes, self.device))
        self.progress["last_eval"] = means["return"]
        self.progress["eval_returns"].append([self.progress["frames"], self.progress["last_eval"]])
        return {f"eval/{name}": value for name, value in means.items()}

    def step(self, data: TensorDictBase) -> dict:
        """One collector batch: store it, update (after the warm-up), evaluate and checkpoint on
        their intervals. Returns the scalars to log at this frame."""
        cfg, progress, updater = self.cfg, self.progress, self.updater
        data = data.reshape(-1)
        self.replay_buffer.extend(data)
        frames = progress["frames"] = progress["frames"] + data.numel()
        metrics = {}
        done = data["next", "done"].squeeze(-1)
        if done.any():
            progress["last_return"] = data["next", "episode_reward"][done].mean().item()
            metrics["train/episode_return"] = progress["last_return"]
            # ended by the env (a fall, a goal) or by the time limit: returns alone cannot tell
            metrics["train/episode_terminated"] = data["next", "terminated"].squeeze(-1)[done].float().mean().item()
            metrics["train/episode_length"] = data["next", "step_count"].squeeze(-1)[done].float().mean().item()
        learning = frames >= cfg.collector.init_random_frames and len(self.replay_buffer) >= updater.batch_size
        if learning:
            self.lines.first_update_starts(frames, self.compiled)
            # the state before this batch's updates is what a NaN in any of them falls back to
            self.guard.remember(self.learning_state())
            for _ in range(cfg.schedule.updates_per_batch):
                self.update_metrics = updater.update(updater.sample(self.replay_buffer))
            self.guard.check(self.loss, updater.num_updates)
            self.lines.first_update_ends()
            if cfg.collector.num_collectors > 1:
                self.collector.update_policy_weights_()
        if learning and frames - progress["last_log"] >= cfg.logger.log_interval:
            elapsed = time.perf_counter() - self.start
            metrics.update({f"train/{k}": v.item() for k, v in self.update_metrics.items()})
            metrics["train/updates"] = updater.num_updates
            metrics["perf/env_steps_per_s"] = (frames - self.first_frames) / elapsed
            metrics["perf/updates_per_s"] = updater.num_updates / (self.seconds_before + elapsed)
            progress["last_log"] = frames
        if cfg.eval.interval and frames % cfg.eval.interval < data.numel():
            metrics.update(self.evaluate())
        if self.logger is not None:
            for key, value in metrics.items():
                self.logger.log_scalar(key, value, step=frames)
        if cfg.checkpoint.interval and frames % cfg.checkpoint.interval < data.numel():
            self.checkpoint()
        return metrics

    def run(self) -> dict:
        """Train until ``collector.total_frames`` or a stop signal, then ``finish()``."""
        cfg, progress = self.cfg, self.progress
        frames = progress["frames"]
        pbar = tqdm(total=cfg.collector.total_frames, initial=frames, desc="frames", dynamic_ncols=True, disable=None)
        self.start_clock()
        failure = None
        try:
            with self.stop, logging_redirect_tqdm():  # log lines print above the bar, not through it
                for data in self.collector:
                    self.step(data)
                    pbar.update(progress["frames"] - frames)
                    frames = progress["frames"]
                    elapsed = time.perf_counter() - self.start
                    updates = self.updater.num_updates
                    pbar.set_postfix(
                        ret=f"{progress['last_return']:.1f}",
                        eval=f"{progress['last_eval']:.1f}",
                        sps=f"{(frames - self.first_frames) / elapsed:.2f}",
                        ups=f"{updates / (self.seconds_before + elapsed):.2f}",
                    )
                    self.lines.step(frames, updates, progress["last_return"], progress["last_eval"])
                    if self.stop.signal is not None:
                        self.interrupted = True
                        print(f"cbdpi: interrupted at frame {frames}: saving a checkpoint", file=sys.stderr)
                        break
        except KeyboardInterrupt:  # a second signal: stop now, mid-update, keeping the last checkpoint
            print(
                f"cbdpi: stopped at frame {progress['frames']} without a new checkpoint; the last one is kept",
                file=sys.stderr,
            )
            self.close()
            raise
        except NonFiniteLossError as err:
            failure = err
        except Exception:
            if self.stop.signal is None:
                raise
            # Ctrl-C reaches the whole process group: it also kills the C++ compiler torch.compile
            # runs during the first updates, which fails that update. Stop as a second signal would.
            print(
                f"cbdpi: interrupted at frame {progress['frames']} while compiling: no new checkpoint", file=sys.stderr
            )
            self.close()
            raise KeyboardInterrupt from None
        finally:
            pbar.close()
            self.collector.shutdown()
        if failure is not None:
            # the state from before the update that produced the NaN/inf, so nothing good is lost
            folder = self.checkpoint(self.guard.last_good)
            self.close()
            raise NonFiniteLossError(f"{failure}; the last good state is saved in {folder}")
        return self.finish()

    def finish(self) -> dict:
        """The final evaluation and checkpoint (each unless just done), ``summary.json``; the summary."""
        cfg, progress = self.cfg, self.progress
        frames = progress["frames"]
        evaluated = progress["eval_returns"] and progress["eval_returns"][-1][0] == frames
        final_eval = bool(cfg.eval.interval and frames and not evaluated and not self.interrupted)
        if final_eval:
            scalars = self.evaluate()
            if self.logger is not None:
                for key, value in scalars.items():
                    self.logger.log_scalar(key, value, step=frames)
        if final_eval or self.saved_at_frame != frames:  # not twice for one state (e.g. stopped right after one)
            self.checkpoint()
        last_eval, last_return = progress["last_eval"], progress["last_return"]
        summary = {
            "eval_returns": progress["eval_returns"],
            "interrupted": self.interrupted,
            "frames": frames,
            "updates": self.updater.num_updates,
            "seconds": progress["seconds"],
            # None, not NaN, where nothing was measured: summary.json stays strict JSON
            "last_eval_return": None if math.isnan(last_eval) else last_eval,
            "last_train_return": None if math.isnan(last_return) else last_return,
            "objective": evaluation_objective(progress["eval_returns"]),
            "code_version": self.code_version,  # of the process that wrote this (a resume may run other code)
        }
        with open(os.path.join(self.run_dir, "summary.json"), "w") as f:
            json.dump(summary, f)
        self.close()
        if self.interrupted:
            how = "the same command" if cfg.resume == "auto" else f"python train.py resume={self.run_dir}"
            log.info(
                "stopped by %s at frame %d with a checkpoint (exit status %d); continue with: %s",
                signal.Signals(self.stop.signal).name,
                frames,
                EXIT_STOPPED,
                how,
            )
        else:
            log.info(
                "finished: %d frames, %d updates, %.0f s; last evaluation return %.1f",
                frames,
                self.updater.num_updates,
                progress["seconds"],
                last_eval,
            )
        return summary

    def close(self) -> None:
        # wandb keeps one run per process until finished: the next job of a sweep needs its own
        if self.logger is not None and hasattr(self.logger.experiment, "finish"):
            self.logger.experiment.finish()
