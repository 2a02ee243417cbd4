"""What a run does around collecting, storing and updating, as hooks its loop calls (in the spirit
of TorchRL's trainer hooks and Stable-Baselines3's callbacks): the NaN guard, the training
scalars, evaluation, the logger, checkpoints, the progress line and the summary. Each is built
from settings and reads the run it is given; each can be tested alone with a stand-in run.

The loop (``cbdpi.run.Run``) calls ``on_start`` once the run is built and restored; for every
collected batch, ``before_updates`` and ``after_updates`` around the batch's updates (once
learning has begun), then ``after_batch`` with the batch's scalars, which a hook may add to;
``at_end`` once when the run ends (finished, stopped by a signal, or failed: ``run.failure``), and
``close`` always. Hooks run in the order ``Run.hooks`` lists them: the logger after the hooks
that make scalars, the summary last. What a hook counts is its own: ``state_dict`` goes into the
run's checkpoints under the hook's ``name``, and ``load_state_dict`` takes it back."""

from __future__ import annotations

import contextlib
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
from cbdpi.errors import NON_FINITE_HINT, NonFiniteLossError, check_finite
from cbdpi.evaluation import episode_means, evaluate_run_policy, evaluation_objective
from cbdpi.log_files import rewind_csv_logs
from cbdpi.process import EXIT_STOPPED
from cbdpi.resume import continue_command

log = logging.getLogger("cbdpi")

SUMMARY_FILE = "summary.json"


def due(frames: int, batch: int, interval: int) -> bool:
    """Whether a batch of ``batch`` frames that ended at ``frames`` crossed a multiple of ``interval``."""
    return bool(interval) and frames % interval < batch


class Hook:
    name = ""  # its key in a checkpoint's "hooks" (a hook that counts nothing needs none)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass

    def on_start(self, run) -> None:
        pass

    def before_updates(self, run) -> None:
        pass

    def after_updates(self, run) -> None:
        pass

    def after_batch(self, run, metrics: dict) -> None:
        pass

    def at_end(self, run, metrics: dict) -> None:
        pass

    def close(self) -> None:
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
    state (networks and optimisers: a few MB) before a batch's updates; after them, a non-finite
    parameter raises ``NonFiniteLossError`` naming it. When a run ends on that error (the guard's,
    or the updater's own on a non-finite loss), the guard puts its copy back into the run first,
    so the checkpoint the end saves holds the last good state."""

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

    def at_end(self, run, metrics: dict) -> None:
        if isinstance(run.failure, NonFiniteLossError) and self.last_good is not None:
            run.load_learning_state(self.last_good)


class TrainScalars(Hook):
    """Every ``interval`` frames once learning has begun: the update's metrics as ``train/*``, the
    update count, and the speeds ``perf/env_steps_per_s`` (this process) and ``perf/updates_per_s``."""

    name = "train_scalars"

    def __init__(self, interval: int):
        self.interval = interval
        self.last_log = 0  # the frame of the last train/ and perf/ scalars

    def state_dict(self) -> dict:
        return {"last_log": self.last_log}

    def load_state_dict(self, state: dict) -> None:
        self.last_log = state.get("last_log", 0)

    def after_batch(self, run, metrics: dict) -> None:
        frames = run.counters.frames
        if not run.learning or frames - self.last_log < self.interval:
            return
        metrics.update({f"train/{k}": v.item() for k, v in run.update_metrics.items()})
        metrics["train/updates"] = run.updater.num_updates
        metrics["perf/env_steps_per_s"] = run.clock.env_steps_per_s(frames)
        metrics["perf/updates_per_s"] = run.clock.updates_per_s(run.updater.num_updates)
        self.last_log = frames


class Evaluation(Hook):
    """Every ``interval`` frames (0: never), and at the end unless the run was just evaluated or
    stopped or failed: ``episodes`` deterministic episodes from the run's fixed start states
    (``cbdpi.evaluation``), as ``eval/*`` scalars. ``returns``: ``[frame, mean return]`` of every
    evaluation of the run."""

    name = "evaluation"

    def __init__(self, interval: int, episodes: int):
        self.interval, self.episodes = interval, episodes
        self.returns: list[list[float]] = []

    @property
    def last(self) -> float:
        """The mean return of the last evaluation (NaN before the first)."""
        return self.returns[-1][1] if self.returns else math.nan

    def state_dict(self) -> dict:
        return {"returns": [list(row) for row in self.returns]}

    def load_state_dict(self, state: dict) -> None:
        self.returns = [list(row) for row in state.get("returns", [])]

    def evaluate(self, run) -> dict:
        means = episode_means(evaluate_run_policy(run.cfg, run.actor, self.episodes, run.device))
        self.returns.append([run.counters.frames, means["return"]])
        return {f"eval/{name}": value for name, value in means.items()}

    def after_batch(self, run, metrics: dict) -> None:
        if due(run.counters.frames, run.batch_frames, self.interval):
            metrics.update(self.evaluate(run))

    def at_end(self, run, metrics: dict) -> None:
        frames, done = run.counters.frames, self.returns
        ended_early = run.interrupted or run.failure is not None
        if self.interval and frames and not (done and done[-1][0] == frames) and not ended_early:
            metrics.update(self.evaluate(run))


class ScalarLogger(Hook):
    """Writes every scalar of a batch (and of the end) to the run's TorchRL logger at its frame.
    The logger is opened when the run starts (``open_logger(wandb_id, resume_frames)``:
    ``cbdpi.builders.make_logger``), once the run knows whether it continues one: a continued
    run's CSV logs are first rewound to its checkpoint, and its wandb run is the one saved."""

    name = "logger"

    def __init__(self, open_logger, csv_dir: str | None = None):
        self.open_logger, self.csv_dir = open_logger, csv_dir
        self.logger = None
        self.wandb_id: str | None = None  # the wandb run a continued run goes on with
        self.step_options: dict = {}

    def state_dict(self) -> dict:
        return {"wandb_id": self.wandb_id}

    def load_state_dict(self, state: dict) -> None:
        self.wandb_id = state.get("wandb_id")

    def on_start(self, run) -> None:
        if run.resumed_from is not None and self.csv_dir is not None:
            rewind_csv_logs(self.csv_dir, run.resumed_from)
        self.logger = self.open_logger(self.wandb_id, run.resumed_from)
        if isinstance(self.logger, WandbLogger):
            self.wandb_id = self.logger.experiment.id
            # wandb's own step is the frame, as the other backends' is: a resumed run rewinds to
            # it. Not committed: the scalars of one frame (a batch's, the end's) make one row,
            # which wandb writes when a later frame is logged or the run finishes.
            self.step_options = {"commit": False, "override_global_step": True}

    def after_batch(self, run, metrics: dict) -> None:
        if self.logger is not None:
            for key, value in metrics.items():
                self.logger.log_scalar(key, value, step=run.counters.frames, **self.step_options)

    at_end = after_batch

    def close(self) -> None:
        # wandb keeps one run per process until finished: the next job of a sweep needs its own
        if self.logger is not None and hasattr(self.logger.experiment, "finish"):
            self.logger.experiment.finish()
        self.logger = None


class Checkpoints(Hook):
    """A checkpoint of the run's state (``run.state_dict()``) every ``interval`` frames (0: only at
    the end), and at the end unless the run was saved at that frame with every evaluation it made
    (``evaluation``: the run's ``Evaluation`` hook), keeping the ``keep`` newest."""

    def __init__(self, interval: int, keep: int = 2, evaluation: Evaluation | None = None):
        self.interval, self.keep, self.evaluation = interval, keep, evaluation
        self.saved_at: int | None = None  # the frame of the newest checkpoint this process wrote
        self.saved_evaluations = 0  # how many evaluations it holds

    def _evaluations(self) -> int:
        return len(self.evaluation.returns) if self.evaluation is not None else 0

    def save(self, run) -> str:
        """Save the run at its current frame; the checkpoint's folder."""
        self.saved_at, self.saved_evaluations = run.counters.frames, self._evaluations()
        return save_checkpoint(run.run_dir, run.state_dict(), run.replay_buffer, self.keep)

    def after_batch(self, run, metrics: dict) -> None:
        if due(run.counters.frames, run.batch_frames, self.interval):
            self.save(run)

    def at_end(self, run, metrics: dict) -> None:
        # not twice for one state: again at a saved frame only if an evaluation came after the save
        if self.saved_at != run.counters.frames or self.saved_evaluations != self._evaluations():
            self.save(run)


def _number(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.1f}"


class Progress(Hook):
    """A log line (readable without a terminal: Hydra sends it to ``<run dir>/train.log``) every
    ``interval`` frames, and at least every ``max_silence`` seconds however slow the frames; one
    line before and after the first update, where ``torch.compile`` spends its time; a tqdm bar
    where stderr is a terminal. The ETA is the frames left at the rate since updates began (the
    warm-up's random frames are far faster than learning ones)."""

    def __init__(
        self,
        total_frames: int,
        interval: int,
        compiled: bool,
        evaluation: Evaluation | None = None,
        max_silence: float = 60.0,
    ):
        self.total, self.interval, self.compiled, self.max_silence = total_frames, interval, compiled, max_silence
        self.evaluation = evaluation  # whose last return the line shows
        self.last_frames, self.last_time = 0, time.perf_counter()
        self.first_update: float | None = None
        self.learning_since: tuple[float, int] | None = None  # (time, frame) the first update ended
        self.bar = None

    def on_start(self, run) -> None:
        self.last_frames, self.last_time = run.counters.frames, time.perf_counter()
        self.bar = tqdm(total=self.total, initial=self.last_frames, desc="frames", dynamic_ncols=True, disable=None)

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
        last_eval = self.evaluation.last if self.evaluation is not None else math.nan
        if self.bar is not None:
            self.bar.update(frames - self.bar.n)
            self.bar.set_postfix(ret=_number(counters.last_return), eval=_number(last_eval))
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
            _number(last_eval),
            self.eta(frames, now),
        )
        self.last_frames, self.last_time = frames, now

    def at_end(self, run, metrics: dict) -> None:
        frames = run.counters.frames
        if run.interrupted:
            name, how = signal.Signals(run.stop.signal).name, continue_command(run.cfg, run.run_dir)
            log.info("stopped by %s at frame %d with a checkpoint (exit status %d); continue with: %s",
                     name, frames, EXIT_STOPPED, how)  # fmt: skip
        elif run.failure is None:
            last = self.evaluation.last if self.evaluation is not None else math.nan
            log.info("finished: %d frames, %d updates, %.0f s; last evaluation return %.1f",
                     frames, run.updater.num_updates, run.clock.seconds(), last)  # fmt: skip

    def close(self) -> None:
        if self.bar is not None:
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
    """At the end (unless the run failed), ``summary.json`` in the run directory: the evaluations
    (``evaluation``: the run's ``Evaluation`` hook), frames, updates, training time, last returns,
    the objective a sweeper optimises, the code version and the machine (its CPU, and the share
    of a core per torch thread this process had: well below 1 when more threads ran than the
    machine has cores, so its times are a shared core's). A run restored to a checkpoint drops
    the summary its stop wrote, which says how far the stopped process got: the logs, rewound to
    the checkpoint, are the record until this process's end writes the next one."""

    name = "summary"

    def __init__(self, evaluation: Evaluation, run_dir: str):
        self.evaluation, self.run_dir = evaluation, run_dir
        self.started = (time.perf_counter(), time.process_time())

    def load_state_dict(self, state: dict) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.remove(os.path.join(self.run_dir, SUMMARY_FILE))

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
        if run.failure is not None:
            return
        counters, returns = run.counters, self.evaluation.returns
        written = {
            "eval_returns": returns,
            "interrupted": run.interrupted,
            "stopped_by": signal.Signals(run.stop.signal).name if run.interrupted else None,
            "frames": counters.frames,
            "updates": run.updater.num_updates,
            "seconds": run.clock.seconds(),
            # None, not NaN, where nothing was measured: summary.json stays strict JSON
            "last_eval_return": None if math.isnan(self.evaluation.last) else self.evaluation.last,
            "last_train_return": None if math.isnan(counters.last_return) else counters.last_return,
            "objective": evaluation_objective(returns),
            "code_version": run.code_version,  # of the process that wrote this (a resume may run other code)
            "machine": self.machine(),  # of that process too
        }
        with open(os.path.join(run.run_dir, SUMMARY_FILE), "w") as f:
            json.dump(written, f)
