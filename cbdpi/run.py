"""One training run: ``Run(cfg, run_dir, resume)`` builds every part (envs, agent, updater,
buffer, collector, hooks), then, continuing a run, restores them all from its newest checkpoint
(``load_state_dict``); ``run()`` feeds the collector's batches to ``step`` until the frame budget,
a stop signal or a non-finite parameter, ends the hooks and returns the run's summary. The run
owns its state: ``state_dict()`` gathers each part's (learning, counters, collector, env, each
hook's own) and is what a checkpoint holds. The loop owns collecting, storing and updating;
evaluation, checkpoints, logging, the NaN guard and the progress line are the hooks of
``cbdpi.hooks``. ``train.py`` is the Hydra wiring around it; the algorithm itself is the updater's
(``cbdpi/algo/updater.py``)."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import os
import shutil
import sys
from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tqdm.contrib.logging import logging_redirect_tqdm

from cbdpi.agent import prepare_process
from cbdpi.algorithms import ALGORITHMS
from cbdpi.builders import (
    make_actor_and_loss,
    make_collector,
    make_env,
    make_logger,
    make_replay_buffer,
    make_updater,
)
from cbdpi.checkpoint import another_configuration, read_checkpoint, rng_state, set_aside, set_rng_state
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.collector_state import collector_progress, restore_collector_env, restore_collector_progress
from cbdpi.counters import RunCounters, TrainingClock, learning_begun
from cbdpi.env_state import env_state
from cbdpi.episode_log import EPISODES_FILE, EpisodeLog, ended_episodes, episode_scalars
from cbdpi.errors import CheckpointWriteError, NonFiniteLossError
from cbdpi.hooks import (
    SUMMARY_FILE,
    Checkpoints,
    Evaluation,
    Hook,
    NonFiniteGuard,
    Progress,
    ScalarLogger,
    Summary,
    TrainScalars,
)
from cbdpi.machine import resolve_device
from cbdpi.process import StopRequest, code_version
from cbdpi.resume import continue_command, finished_error, finished_frames
from cbdpi.rule import describe_rule
from cbdpi.run_lock import run_lock

log = logging.getLogger("cbdpi")


def train(cfg: DictConfig, run_dir: str, resume: bool = False, hooks: Sequence[Hook] = ()) -> dict:
    """Build the run, train it to ``collector.total_frames`` (or a stop signal); its summary.
    ``hooks``: more hooks, after the run's own."""
    setting = f"resume={run_dir!r}" if resume else f"hydra.run.dir={run_dir!r}"
    with run_lock(run_dir, setting):
        total = cfg.collector.total_frames
        if resume and (frames := finished_frames(run_dir, total)) is not None:
            raise finished_error(run_dir, frames, total)
        return Run(cfg, run_dir, resume, hooks).run()


def describe(run: Run) -> str:
    """What a run's first log line says it is."""
    cfg, nets = run.cfg, ALGORITHMS[run.cfg.algo].describe(run.cfg)
    return (
        f"env {cfg.env.name}, algo {cfg.algo}, {nets}, device {run.device}, precision {cfg.precision}, "
        f"compile {'on' if run.compiled else 'off'}, frames {run.counters.frames}/{cfg.collector.total_frames}, "
        f"code {run.code_version or '(not a git checkout)'}"
    )


class Run:
    """A run's parts (envs, agent, updater, buffer, collector), counters and hooks, and the loop."""

    def __init__(self, cfg: DictConfig, run_dir: str, resume: bool = False, hooks: Sequence[Hook] = ()):
        prepare_process(cfg)  # train.py's checks and seeding, shared with make_cbdpi
        self.cfg, self.run_dir = cfg, run_dir
        self.device = resolve_device(cfg.device)
        self.env = make_env(cfg.env, cfg.seed)
        self.actor, self.loss = make_actor_and_loss(cfg, self.env, self.device)
        self.updater = make_updater(cfg, self.loss)
        self.replay_buffer = make_replay_buffer(cfg, run_dir, self.env, self.device)
        self.collector = make_collector(cfg, self.env, self.actor, self.device)
        self.compiled = bool(getattr(self.loss, "compiled", getattr(self.updater, "compiled", False)))
        self.counters, self.clock = RunCounters(), TrainingClock(0, 0.0)
        self.evaluation = Evaluation(cfg.eval.interval, cfg.eval.episodes)  # its returns are the run's result
        self.hooks = [*run_hooks(cfg, run_dir, self.compiled, self.evaluation), *hooks]
        self.stop, self.code_version = StopRequest(), code_version()
        self.batch_frames, self.update_metrics = cfg.collector.frames_per_batch, {}
        self.ended_episodes: list[dict] = []  # the episodes the last batch ended (cbdpi.episode_log)
        self.interrupted, self.failure = False, None  # stopped by a signal; a NonFiniteLossError
        self.resumed_from: int | None = None  # the frame of the checkpoint this process continues from
        self.started = self.closed = False
        if resume:
            _continue_from_checkpoint(self)
        OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)
        log.info("%s %s: %s", "resuming" if resume else "starting", run_dir, describe(self))
        if cfg.algo == "cbdpi" and (derived := describe_rule(cfg)):
            log.info(derived)

    def learning_state(self) -> dict:
        return {"loss": self.loss.state_dict(), "updater": self.updater.state_dict(), "rng": rng_state()}

    def load_learning_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.updater.load_state_dict(state["updater"])
        set_rng_state(state["rng"])

    def state_dict(self) -> dict:
        """Everything the run needs to continue exactly: what a checkpoint holds (with the replay
        buffer, which ``cbdpi.checkpoint`` writes beside it)."""
        counters = dataclasses.replace(self.counters, seconds=self.clock.seconds())
        return {
            **self.learning_state(),
            "frames": counters.frames,
            "progress": counters.state_dict(),
            "hooks": {hook.name: hook.state_dict() for hook in self.hooks if hook.name},
            "collector": collector_progress(self.collector),
            "env": env_state(self.env),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a freshly built run to ``state`` (``state_dict()``'s, or a checkpoint's of an
        older layout, whose counters held what the hooks count now)."""
        self.load_learning_state(state)
        self.counters = RunCounters.from_state_dict(state["progress"])
        self.clock = TrainingClock(self.counters.frames, self.counters.seconds)
        hook_states = state.get("hooks") or _hook_states_of_older_layout(state["progress"])
        for hook in self.hooks:
            if hook.name:
                hook.load_state_dict(hook_states.get(hook.name, {}))
        frames = state["frames"]
        progress = state.get("collector") or {"frames": frames, "iter": frames // self.cfg.collector.frames_per_batch}
        restore_collector_progress(self.collector, progress)
        restore_collector_env(self.collector, self.env, state["env"])
        self.resumed_from = frames
        set_rng_state(state["rng"])  # last: building and restoring drew random numbers

    @property
    def learning(self) -> bool:
        warm_up, batch = self.cfg.collector.init_random_frames, self.updater.batch_size
        return learning_begun(self.counters.frames, len(self.replay_buffer), warm_up, batch)

    def step(self, data: TensorDictBase) -> dict:
        """One collector batch: store it, update (once learning has begun), then the hooks.
        Returns the scalars logged at this frame."""
        self.start()
        # before the reshape: an episode's env step comes from its time index (the last dimension)
        self.ended_episodes = ended_episodes(data, self.counters.frames, self.cfg.env.name)
        data = data.reshape(-1)
        self.replay_buffer.extend(data)
        self.counters.frames += data.numel()
        self.batch_frames = data.numel()
        metrics = episode_scalars(self.ended_episodes)
        if self.ended_episodes:
            self.counters.last_return = metrics["train/episode_return"]
        if self.learning:
            for hook in self.hooks:
                hook.before_updates(self)
            for _ in range(self.cfg.schedule.updates_per_batch):
                self.update_metrics = self.updater.update(self.updater.sample(self.replay_buffer))
            for hook in self.hooks:
                hook.after_updates(self)
            if self.cfg.collector.num_collectors > 1:
                self.collector.update_policy_weights_()
        for hook in self.hooks:
            hook.after_batch(self, metrics)
        return metrics

    def start(self) -> None:
        """The hooks' starts (the logger opens, a continued run's logs are rewound), once; ``run``
        and the first ``step`` call it."""
        if not self.started:
            self.started = True
            for hook in self.hooks:
                hook.on_start(self)
            self.clock.restart(self.counters.frames)

    def run(self) -> dict:
        """Train until ``collector.total_frames``, a stop signal or a non-finite parameter, then
        ``finish()``; the summary."""
        with _ending(self), self.stop, logging_redirect_tqdm():  # log lines print above the bar
            self.start()
            try:
                for data in self.collector:
                    self.step(data)
                    if self.stop.signal is not None:
                        self.interrupted = True
                        print(
                            f"cbdpi: interrupted at frame {self.counters.frames}: saving a checkpoint", file=sys.stderr
                        )
                        break
            except NonFiniteLossError as err:  # the guard puts the last good state back at the end
                self.failure = err
            except Exception:
                if self.stop.signal is None:
                    raise
                # Ctrl-C reaches the whole process group: it also kills the C++ compiler
                # torch.compile runs during the first updates, which fails that update. Stop as
                # a second signal would.
                raise KeyboardInterrupt("while compiling: no new checkpoint") from None
        return self.finish()

    def finish(self) -> dict:
        """The hooks' ends (a final evaluation and checkpoint, each unless just done, then
        ``summary.json``) and the run closed; the summary. A ``NonFiniteLossError`` where the run
        failed, naming the checkpoint that holds its last good state."""
        with _ending(self):
            self.start()
            metrics = {}
            for hook in self.hooks:
                hook.at_end(self, metrics)
        self.close()
        if self.failure is not None:
            where = latest_checkpoint(self.run_dir)
            raise NonFiniteLossError(f"{self.failure}; the last good state is saved in {where}") from None
        with open(os.path.join(self.run_dir, SUMMARY_FILE)) as f:
            return json.load(f)

    def close(self) -> None:
        """Shut the collector down (after the end's checkpoint, which holds its progress), then
        the hooks (the logger's run, the progress bar); once."""
        if not self.closed:
            self.closed = True
            self.collector.shutdown()
            for hook in self.hooks:
                hook.close()


def _continue_from_checkpoint(run: Run) -> None:
    """Restore ``run`` from its newest usable checkpoint (its replay buffer's rows included)."""
    setting = f"resume={run.run_dir!r}"
    if run.cfg.replay_buffer.memmap:  # the killed run's live buffer files: the checkpoint's copy wins
        shutil.rmtree(os.path.join(run.run_dir, "replay_buffer"), ignore_errors=True)
    folder, state, unusable = read_checkpoint(run.run_dir, run.replay_buffer, setting, resuming=True)
    try:
        run.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError) as err:  # missing or unexpected keys, other shapes
        raise another_configuration(setting, folder, err) from None
    set_aside(folder, unusable)


@contextlib.contextmanager
def _ending(run: Run):
    """Every way out of ``run`` but its end closes it; a refused checkpoint write says what to do."""
    try:
        yield
    except KeyboardInterrupt as stop:  # a second signal: stop now, mid-update, keeping the last checkpoint
        how = str(stop) or "without a new checkpoint; the last one is kept"
        print(f"cbdpi: stopped at frame {run.counters.frames} {how}", file=sys.stderr)
        run.close()
        raise KeyboardInterrupt from None
    except CheckpointWriteError as err:
        run.close()
        then = "then continue with: " + continue_command(run.cfg, run.run_dir)
        if latest_checkpoint(run.run_dir) is None:  # nothing to continue from
            then = "then run the same command again"
        raise CheckpointWriteError(f"{err}; make room (or raise the file-size limit), {then}") from None
    except BaseException:
        run.close()
        raise


def run_hooks(cfg, run_dir: str, compiled: bool, evaluation: Evaluation) -> list[Hook]:
    """A run's own hooks, in the order they act, ``evaluation`` among them."""
    exp_dir = os.path.join(run_dir, cfg.logger.exp_name)
    csv_dir = os.path.join(exp_dir, "scalars") if cfg.logger.backend == "csv" else None  # TorchRL's CSV layout
    return [
        NonFiniteGuard(),
        TrainScalars(cfg.logger.log_interval),
        evaluation,
        ScalarLogger(functools.partial(make_logger, cfg, run_dir), csv_dir),  # after the scalars' makers
        EpisodeLog(os.path.join(exp_dir, EPISODES_FILE)),
        Checkpoints(cfg.checkpoint.interval, cfg.checkpoint.keep, evaluation),
        Progress(cfg.collector.total_frames, cfg.logger.log_interval, compiled, evaluation),
        Summary(evaluation, run_dir),  # last: it reads what the others did at the end
    ]


def _hook_states_of_older_layout(progress: dict) -> dict:
    """What a checkpoint whose counters held everything says of each hook's count."""
    return {
        "train_scalars": {"last_log": progress.get("last_log", 0)},
        "evaluation": {"returns": progress.get("eval_returns", [])},
        "logger": {"wandb_id": progress.get("wandb_id")},
    }
