"""One training run: ``Run(cfg, run_dir, resume)`` builds it (fresh, or restored from its last
checkpoint), ``run()`` feeds the collector's batches to ``step`` until the frame budget or a stop
signal, and ``finish()`` ends it and writes ``summary.json``. The loop owns collecting, storing
and updating; evaluation, checkpoints, logging, the NaN guard and the progress line are the hooks
of ``cbdpi.hooks``. ``train.py`` is the Hydra wiring around it; the algorithm itself is the
updater's (``cbdpi/algo/updater.py``)."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import sys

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
    resolve_device,
)
from cbdpi.checkpoint import restore_learning, rewind_csv_logs, rng_state, set_rng_state
from cbdpi.counters import RunCounters, TrainingClock, learning_begun
from cbdpi.env_state import restore_collector_env
from cbdpi.episode_log import EPISODES_FILE, EpisodeLog, ended_episodes, episode_scalars
from cbdpi.errors import CheckpointWriteError, NonFiniteLossError
from cbdpi.hooks import Checkpoints, Evaluation, Logging, NonFiniteGuard, Progress, Summary, TrainScalars
from cbdpi.run_dir import finished_error, latest_checkpoint, run_lock
from cbdpi.runtime import EXIT_STOPPED, StopRequest, code_version

log = logging.getLogger("cbdpi")


def train(cfg: DictConfig, run_dir: str, resume: bool = False) -> dict:
    """Build the run, train it to ``collector.total_frames`` (or a stop signal); its summary."""
    with run_lock(run_dir, f"resume={run_dir!r}" if resume else f"hydra.run.dir={run_dir!r}"):
        return Run(cfg, run_dir, resume).run()


def describe(cfg: DictConfig, device, compiled: bool, frames: int, code: str | None) -> str:
    """What a run's first log line says it is."""
    nets = ALGORITHMS[cfg.algo].describe(cfg)
    return (
        f"env {cfg.env.name}, algo {cfg.algo}, {nets}, device {device}, precision {cfg.precision}, "
        f"compile {'on' if compiled else 'off'}, frames {frames}/{cfg.collector.total_frames}, "
        f"code {code or '(not a git checkout)'}"
    )


class Run:
    """A run's parts (envs, agent, updater, buffer, collector, logger), counters and hooks."""

    def __init__(self, cfg: DictConfig, run_dir: str, resume: bool = False):
        prepare_process(cfg)  # train.py's checks and seeding, shared with make_cbdpi
        self.cfg, self.run_dir = cfg, run_dir
        self.device = resolve_device(cfg.device)
        self.env = make_env(cfg.env, cfg.seed)
        self.actor, self.loss = make_actor_and_loss(cfg, self.env, self.device)
        self.updater = make_updater(cfg, self.loss)
        self.replay_buffer = make_replay_buffer(cfg, run_dir, self.env, self.device)
        self.counters = RunCounters()
        saved = self._restore() if resume else None  # restores the counters too
        self.collector = make_collector(cfg, self.env, self.actor, self.counters.frames, self.device)
        if saved is not None:
            restore_collector_env(self.collector, self.env, saved["env"])
            rewind_csv_logs(os.path.join(run_dir, cfg.logger.exp_name), saved["frames"])
            # the stop's summary says how far the stopped process got; from here the logs, rewound
            # to the checkpoint, are the record, and this process's end writes the next summary
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(run_dir, "summary.json"))
        logger = make_logger(cfg, run_dir, self.counters.wandb_id, saved["frames"] if saved is not None else None)
        if cfg.logger.backend == "wandb":
            self.counters.wandb_id = logger.experiment.id
        if saved is not None:
            set_rng_state(saved["rng"])  # last: building everything above drew random numbers
        OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)
        compiled = bool(getattr(self.loss, "compiled", getattr(self.updater, "compiled", False)))
        self.clock = TrainingClock(self.counters.frames, self.counters.seconds)
        self.batch_frames, self.update_metrics, self.interrupted = cfg.collector.frames_per_batch, {}, False
        self.ended_episodes: list[dict] = []  # the episodes the last batch ended (cbdpi.episode_log)
        self.guard, self.checkpoints = NonFiniteGuard(), Checkpoints(cfg.checkpoint.interval, cfg.checkpoint.keep)
        self.logging, self.summary = Logging(logger), Summary()
        self.progress = Progress(cfg.collector.total_frames, self.counters.frames, cfg.logger.log_interval, compiled)
        self.hooks = [
            self.guard,
            TrainScalars(cfg.logger.log_interval),
            Evaluation(cfg.eval.interval, cfg.eval.episodes),
            self.logging,  # after the hooks that make scalars
            EpisodeLog(os.path.join(run_dir, cfg.logger.exp_name, EPISODES_FILE)),  # rewound with the CSV logs
            self.checkpoints,
            self.progress,  # its line shows this batch's evaluation
            self.summary,  # last: it reads what the others did at the end
        ]
        self.stop, self.code_version = StopRequest(), code_version()
        what = describe(cfg, self.device, compiled, self.counters.frames, self.code_version)
        log.info("%s %s: %s", "resuming" if resume else "starting", run_dir, what)

    def _restore(self) -> dict:
        cfg, run_dir = self.cfg, self.run_dir
        if cfg.replay_buffer.memmap:  # the killed run's live buffer files: the checkpoint's copy wins
            shutil.rmtree(os.path.join(run_dir, "replay_buffer"), ignore_errors=True)
        saved = restore_learning(run_dir, self.loss, self.updater, self.replay_buffer, resuming=True)
        if saved["frames"] >= cfg.collector.total_frames:
            raise finished_error(run_dir, saved["frames"], cfg.collector.total_frames)
        self.counters = RunCounters.from_state_dict(saved["progress"])
        return saved

    @property
    def learning(self) -> bool:
        cfg = self.cfg
        return learning_begun(
            self.counters.frames, len(self.replay_buffer), cfg.collector.init_random_frames, self.updater.batch_size
        )

    def learning_state(self) -> dict:
        return {"loss": self.loss.state_dict(), "updater": self.updater.state_dict(), "rng": rng_state()}

    def step(self, data: TensorDictBase) -> dict:
        """One collector batch: store it, update (once learning has begun), then the hooks.
        Returns the scalars logged at this frame."""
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

    def run(self) -> dict:
        """Train until ``collector.total_frames`` or a stop signal, then ``finish()``."""
        self.clock.restart(self.counters.frames)
        try:
            with self.stop, logging_redirect_tqdm():  # log lines print above the bar, not through it
                for data in self.collector:
                    self.step(data)
                    if self.stop.signal is not None:
                        self.interrupted = True
                        print(
                            f"cbdpi: interrupted at frame {self.counters.frames}: saving a checkpoint", file=sys.stderr
                        )
                        break
        except KeyboardInterrupt:  # a second signal: stop now, mid-update, keeping the last checkpoint
            self._stopped_without_checkpoint("without a new checkpoint; the last one is kept")
            raise
        except CheckpointWriteError as err:
            self.close()
            raise self._write_failed(err) from None
        except NonFiniteLossError as err:
            # the state from before the update that produced the NaN/inf, so nothing good is lost
            folder = self.checkpoints.save(self, self.guard.last_good)
            self.close()
            raise NonFiniteLossError(f"{err}; the last good state is saved in {folder}") from None
        except Exception:
            if self.stop.signal is None:
                raise
            # Ctrl-C reaches the whole process group: it also kills the C++ compiler torch.compile
            # runs during the first updates, which fails that update. Stop as a second signal would.
            self._stopped_without_checkpoint("while compiling: no new checkpoint")
            raise KeyboardInterrupt from None
        finally:
            self.progress.close()
            self.collector.shutdown()
        return self.finish()

    def _continue_with(self) -> str:
        return "the same command" if self.cfg.resume == "auto" else f"python train.py resume={self.run_dir}"

    def _write_failed(self, err: CheckpointWriteError) -> CheckpointWriteError:
        then = "then continue with: " + self._continue_with()
        if latest_checkpoint(self.run_dir) is None:  # nothing to continue from
            then = "then run the same command again"
        return CheckpointWriteError(f"{err}; make room (or raise the file-size limit), {then}")

    def _stopped_without_checkpoint(self, how: str) -> None:
        print(f"cbdpi: stopped at frame {self.counters.frames} {how}", file=sys.stderr)
        self.close()

    def finish(self) -> dict:
        """The hooks' ends (a final evaluation and checkpoint, each unless just done, then
        ``summary.json``); the summary."""
        metrics = {}
        try:
            for hook in self.hooks:
                hook.at_end(self, metrics)
        except CheckpointWriteError as err:
            self.close()
            raise self._write_failed(err) from None
        counters, summary = self.counters, self.summary.written
        self.close()
        if self.interrupted:
            how = self._continue_with()
            name = signal.Signals(self.stop.signal).name
            log.info(
                "stopped by %s at frame %d with a checkpoint (exit status %d); continue with: %s",
                *(name, counters.frames, EXIT_STOPPED, how),
            )
        else:
            log.info(
                "finished: %d frames, %d updates, %.0f s; last evaluation return %.1f",
                *(counters.frames, self.updater.num_updates, counters.seconds, counters.last_eval),
            )
        return summary

    def close(self) -> None:
        self.logging.close()
