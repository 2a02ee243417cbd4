"""What a run does around collecting, storing and updating, as hooks its loop calls (in the spirit
of TorchRL's trainer hooks and Stable-Baselines3's callbacks): the NaN guard, the training
scalars, evaluation, the logger, checkpoints, the progress line and the summary. Each is built from settings
and reads the run it is given; each can be tested alone with a stand-in run.

The loop (``cbdpi.run.Run``) calls, for every collected batch: ``before_updates`` and
``after_updates`` around the batch's updates (once learning has begun), then ``after_batch`` with
the batch's scalars, which a hook may add to; ``finish()`` calls ``at_end`` once. Hooks run in
the order ``Run.hooks`` lists them: the logger after the hooks that make scalars, the progress
line last."""

from __future__ import annotations

import copy
import datetime
import json
import logging
import math
import os
import signal
import time

import numpy as np
import torch
from torch.utils._pytree import tree_map
from torchrl.record.loggers.wandb import WandbLogger
from tqdm import tqdm

from cbdpi.checkpoint import save_checkpoint
from cbdpi.env_state import env_state
from cbdpi.errors import NON_FINITE_HINT, check_finite
from cbdpi.evaluation import episode_means, evaluate_run_policy
from cbdpi.run_dir import evaluation_objective

log = logging.getLogger("cbdpi")


def due(frames: int, batch: int, interval: int) -> bool:
    """Whether a batch of ``batch`` frames that ended at ``frames`` crossed a multiple of ``interval``."""
    return bool(interval) and frames % interval < batch


class Hook:
    def before_updates(self, run) -> None:
        pass

    def after_updates(self, run) -> None:
        pass

    def after_batch(self, run, metrics: dict) -> None:
        pass

    def at_end(self, run, metrics: dict) -> None:
        pass


def _clone(value):
    # tree_map rebuilds every dict, list and tuple; of the leaves only tensors and arrays can
    # change in place (the rest of a state dict: numbers, strings, None)
    if isinstance(value, torch.Tensor):
        return value.detach().clone()
    if isinstance(value, np.ndarray):
        return value.copy()
    return value if isinstance(value, (int, float, str, bool, type(None))) else copy.deepcopy(value)


class NonFiniteGuard(Hook):
    """Stops a run at the first non-finite parameter: ``remember`` keeps a copy of the learning
    state (networks and optimisers: a few MB) before a batch's updates, ``check`` after them raises
    ``NonFiniteLossError`` naming the parameter, and ``last_good`` is the copy the run then saves."""

    def __init__(self):
        self.last_good: dict | None = None

    def remember(self, state: dict) -> None:
        self.last_good = tree_map(_clone, state)

    @staticmethod
    def check(module: torch.nn.Module, num_updates: int) -> None:
        params = [p.detach() for p in module.parameters()]
        # one fused pass over all of them: a NaN or inf makes the total norm non-finite (so can
        # finite values whose norm overflows, which the exact check then clears)
        if not params or bool(torch.nn.utils.get_total_norm(params).isfinite()):
            return
        named = ((f"parameter {name}", param) for name, param in module.named_parameters())
        check_finite(named, f" during update {num_updates}: {NON_FINITE_HINT}")

    def before_updates(self, run) -> None:
        self.remember(run.learning_state())

    def after_updates(self, run) -> None:
        self.check(run.loss, run.updater.num_updates)


class TrainScalars(Hook):
    """Every ``interval`` frames once learning has begun: the update's metrics as ``train/*``, the
    update count, and the speeds ``perf/env_steps_per_s`` (this process) and ``perf/updates_per_s``."""

    def __init__(self, interval: int):
        self.interval = interval

    def after_batch(self, run, metrics: dict) -> None:
        counters = run.counters
        if not run.learning or counters.frames - counters.last_log < self.interval:
            return
        metrics.update({f"train/{k}": v.item() for k, v in run.update_metrics.items()})
        metrics["train/updates"] = run.updater.num_updates
        metrics["perf/env_steps_per_s"] = run.clock.env_steps_per_s(counters.frames)
        metrics["perf/updates_per_s"] = run.clock.updates_per_s(run.updater.num_updates)
        counters.last_log = counters.frames


class Evaluation(Hook):
    """Every ``interval`` frames (0: never), and at the end unless the run was just evaluated or
    stopped: ``episodes`` deterministic episodes from the run's fixed start states
    (``cbdpi.evaluation``), as ``eval/*`` scalars."""

    def __init__(self, interval: int, episodes: int):
        self.interval, self.episodes = interval, episodes

    def evaluate(self, run) -> dict:
        means = episode_means(evaluate_run_policy(run.cfg, run.actor, self.episodes, run.device))
        run.counters.last_eval = means["return"]
        run.counters.eval_returns.append([run.counters.frames, means["return"]])
        return {f"eval/{name}": value for name, value in means.items()}

    def after_batch(self, run, metrics: dict) -> None:
        if due(run.counters.frames, run.batch_frames, self.interval):
            metrics.update(self.evaluate(run))

    def at_end(self, run, metrics: dict) -> None:
        frames, done = run.counters.frames, run.counters.eval_returns
        if self.interval and frames and not (done and done[-1][0] == frames) and not run.interrupted:
            metrics.update(self.evaluate(run))


class Logging(Hook):
    """Writes every scalar of a batch (and of the end) to the run's TorchRL logger at its frame."""

    def __init__(self, logger):
        self.logger = logger
        # wandb's own step is the frame, as the other backends' is: a resumed run rewinds to it.
        # Not committed: the scalars of one frame (a batch's, the end's) make one row, which wandb
        # writes when a later frame is logged or the run finishes.
        wandb = isinstance(logger, WandbLogger)
        self.step_options = {"commit": False, "override_global_step": True} if wandb else {}

    def after_batch(self, run, metrics: dict) -> None:
        if self.logger is not None:
            for key, value in metrics.items():
                self.logger.log_scalar(key, value, step=run.counters.frames, **self.step_options)

    at_end = after_batch

    def close(self) -> None:
        # wandb keeps one run per process until finished: the next job of a sweep needs its own
        if self.logger is not None and hasattr(self.logger.experiment, "finish"):
            self.logger.experiment.finish()


class Checkpoints(Hook):
    """A checkpoint every ``interval`` frames (0: only at the end), and at the end unless the run
    was saved at that frame with every evaluation it made, keeping the ``keep`` newest; ``save``
    also keeps the guard's last good state after a NaN."""

    def __init__(self, interval: int, keep: int = 2):
        self.interval, self.keep = interval, keep
        self.saved_at: int | None = None  # the frame of the newest checkpoint this process wrote
        self.saved_evaluations = 0  # how many evaluations it holds

    def save(self, run, learning_state: dict | None = None) -> str:
        """Save the run at its current frame (``learning_state``: default the live one); its folder."""
        counters = run.counters
        self.saved_at, counters.seconds = counters.frames, run.clock.seconds()
        self.saved_evaluations = len(counters.eval_returns)
        state = {
            **(learning_state or run.learning_state()),
            "frames": counters.frames,
            "progress": counters.state_dict(),
            "env": env_state(run.env),
        }
        return save_checkpoint(run.run_dir, state, run.replay_buffer, self.keep)

    def after_batch(self, run, metrics: dict) -> None:
        if due(run.counters.frames, run.batch_frames, self.interval):
            self.save(run)

    def at_end(self, run, metrics: dict) -> None:
        # not twice for one state: again at a saved frame only if an evaluation came after the save
        counters = run.counters
        if self.saved_at != counters.frames or self.saved_evaluations != len(counters.eval_returns):
            self.save(run)


def _number(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.1f}"


class Progress(Hook):
    """A log line (readable without a terminal: Hydra sends it to ``<run dir>/train.log``) every
    ``interval`` frames, and at least every ``max_silence`` seconds however slow the frames; one
    line before and after the first update, where ``torch.compile`` spends its time; a tqdm bar
    where stderr is a terminal. The ETA is the frames left at the rate since updates began (the
    warm-up's random frames are far faster than learning ones)."""

    def __init__(self, total_frames: int, frames: int, interval: int, compiled: bool, max_silence: float = 60.0):
        self.total, self.interval, self.compiled, self.max_silence = total_frames, interval, compiled, max_silence
        self.last_frames, self.last_time = frames, time.perf_counter()
        self.first_update: float | None = None
        self.learning_since: tuple[float, int] | None = None  # (time, frame) the first update ended
        self.bar = tqdm(total=total_frames, initial=frames, desc="frames", dynamic_ncols=True, disable=None)

    def before_updates(self, run) -> None:
        if self.first_update is None:
            self.first_update = time.perf_counter()
            how = "compiling (torch.compile: seconds to minutes)" if self.compiled else "(not compiled)"
            log.info("first update at frame %d: %s", run.counters.frames, how)

    def after_updates(self, run) -> None:
        if self.learning_since is None:
            self.learning_since = (time.perf_counter(), run.counters.frames)
            log.info("first update done in %.1f s", self.learning_since[0] - self.first_update)

    def eta(self, frames: int, now: float) -> str:
        if self.learning_since is None or frames <= self.learning_since[1]:
            return "n/a"
        rate = (frames - self.learning_since[1]) / max(now - self.learning_since[0], 1e-9)
        return str(datetime.timedelta(seconds=round((self.total - frames) / rate)))

    def after_batch(self, run, metrics: dict) -> None:
        counters, clock, updates = run.counters, run.clock, run.updater.num_updates
        frames, now = counters.frames, time.perf_counter()
        self.bar.update(frames - self.bar.n)
        self.bar.set_postfix(ret=_number(counters.last_return), eval=_number(counters.last_eval))
        quiet = now - self.last_time >= self.max_silence
        if frames - self.last_frames < self.interval and frames < self.total and not quiet:
            return
        log.info(
            "frame %d/%d (%.0f%%) | %.2f env steps/s | %.2f updates/s | train return %s | eval return %s | ETA %s",
            frames,
            self.total,
            100 * frames / self.total,
            clock.env_steps_per_s(frames),
            clock.updates_per_s(updates),
            _number(counters.last_return),
            _number(counters.last_eval),
            self.eta(frames, now),
        )
        self.last_frames, self.last_time = frames, now

    def close(self) -> None:
        self.bar.close()


def cpu_model() -> str:
    """The CPU's model name (Linux), else what ``platform`` says."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


class Summary(Hook):
    """At the end, ``summary.json`` in the run directory: the evaluations, frames, updates,
    training time, last returns, the objective a sweeper optimises, the code version and the
    machine (its CPU, and the share of a core per torch thread this process had: well below 1
    when more threads ran than the machine has cores, so its times are a shared core's)."""

    def __init__(self):
        self.written: dict | None = None
        self.started = (time.perf_counter(), time.process_time())

    def machine(self) -> dict:
        wall, cpu = time.perf_counter() - self.started[0], time.process_time() - self.started[1]
        threads = torch.get_num_threads()
        return {
            "cpu": cpu_model(),
            "logical_cpus": os.cpu_count(),
            "threads": threads,
            "core_share": round(cpu / (wall * threads), 3) if wall > 0 else None,
        }

    def at_end(self, run, metrics: dict) -> None:
        counters = run.counters
        self.written = {
            "eval_returns": counters.eval_returns,
            "interrupted": run.interrupted,
            "stopped_by": signal.Signals(run.stop.signal).name if run.interrupted else None,
            "frames": counters.frames,
            "updates": run.updater.num_updates,
            "seconds": counters.seconds,
            # None, not NaN, where nothing was measured: summary.json stays strict JSON
            "last_eval_return": None if math.isnan(counters.last_eval) else counters.last_eval,
            "last_train_return": None if math.isnan(counters.last_return) else counters.last_return,
            "objective": evaluation_objective(counters.eval_returns),
            "code_version": run.code_version,  # of the process that wrote this (a resume may run other code)
            "machine": self.machine(),  # of that process too
        }
        with open(os.path.join(run.run_dir, "summary.json"), "w") as f:
            json.dump(self.written, f)
