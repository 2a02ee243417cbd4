"""Continuous BDPI training: ``python train.py env=BipedalWalker-v3 critics=16``.

Hydra's entry point: the command line is checked before Hydra creates anything
(``cbdpi.command_line``), then Hydra composes the configuration and this hands it to
``cbdpi.run.train`` (the training loop); the algorithm lives in ``cbdpi/algo/``.
``python train.py resume=<run dir>`` continues a run from its last checkpoint;
``resume=auto`` makes the run's own directory decide: start it, continue it from its
checkpoint, or say it finished (exit 0), which is what lets a multirun continue where it stopped.
"""

from __future__ import annotations

import json
import os
import shutil
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from cbdpi.command_line import check_command_line  # the schema and conf/'s resolvers come with it
from cbdpi.errors import CheckpointWriteError, ConfigError, NonFiniteLossError
from cbdpi.labels import run_label
from cbdpi.process import EXIT_STOPPED, EXIT_WRITE_FAILED, requeue_through_submitit
from cbdpi.resume import RunFinished, auto_resume_config, resume_config, saved_label

CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from cbdpi.hydra_record import ContinuationRecord
    from cbdpi.run import train  # torch and TorchRL load here, after the command line's check

    hydra_cfg = HydraConfig.get()
    resuming = cfg.resume not in (None, "auto")
    try:
        if resuming:
            run_dir = os.path.abspath(cfg.resume)
            cfg = resume_config(cfg, run_dir, hydra_cfg.overrides.task)
        else:
            run_dir = hydra_cfg.runtime.output_dir
            if cfg.resume == "auto":
                try:
                    cfg, resuming = auto_resume_config(cfg, run_dir)
                except RunFinished as done:
                    print(f"cbdpi: {done}", file=sys.stderr)
                    return _saved_objective(run_dir)
                stale = os.path.join(run_dir, str(cfg.logger.exp_name))
                if not resuming and os.path.isdir(stale):  # logs of an attempt that saved no checkpoint
                    print(
                        f"cbdpi: warning: {run_dir} held a run without a checkpoint; starting it again", file=sys.stderr
                    )
                    shutil.rmtree(stale)
            if cfg.label is None:  # derived from the command line, or the run's own where it continues
                cfg.label = saved_label(run_dir) if resuming else run_label(cfg.algo, hydra_cfg.overrides.task)
            if hydra_cfg.mode == RunMode.MULTIRUN and cfg.logger.wandb.group is None:
                cfg.logger.wandb.group = hydra_cfg.sweep.dir  # jobs of one sweep, grouped in wandb
        hooks = [ContinuationRecord(hydra_cfg.overrides.task)] if resuming else []
        summary = train(cfg, run_dir, resume=resuming, hooks=hooks)
    except (ConfigError, NonFiniteLossError) as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    except CheckpointWriteError as err:  # the disk is full: the checkpoints before are intact
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(EXIT_WRITE_FAILED)
    except KeyboardInterrupt:
        sys.exit(130)
    if summary["interrupted"]:
        if cfg.resume == "auto":  # a requeued job continues from the checkpoint just saved
            requeue_through_submitit(summary["stopped_by"])
        sys.exit(EXIT_STOPPED)
    return summary["objective"]  # what a Hydra sweeper optimises (cbdpi.evaluation.evaluation_objective)


def _saved_objective(run_dir: str) -> float | None:
    path = os.path.join(run_dir, "summary.json")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f).get("objective")


if __name__ == "__main__":
    try:  # everything that can be refused, refused before Hydra creates a directory
        check_command_line(sys.argv[1:], CONFIG_DIR)
    except RunFinished as done:  # resume=auto on a finished run: nothing to do, nothing touched
        print(f"cbdpi: {done}", file=sys.stderr)
        sys.exit(0)
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    main()
