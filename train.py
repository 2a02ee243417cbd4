"""Continuous BDPI training: ``python train.py env=BipedalWalker-v3 critics=16``.

Hydra's entry point: composes the configuration, checks it, and hands it to ``cbdpi.run.Run``
(the training loop); the algorithm lives in ``cbdpi/algo/``.
``python train.py resume=<run dir>`` continues a run from its last checkpoint;
``resume=auto`` makes the run's own directory decide: start it, continue it from its
checkpoint, or say it finished (exit 0), which is what lets a multirun continue where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from cbdpi.command_line import check_command_line
from cbdpi.errors import CheckpointWriteError, ConfigError, NonFiniteLossError
from cbdpi.labels import run_label
from cbdpi.run_dir import (
    RunFinished,
    auto_resume_config,
    discard_new_directories,
    discard_resume_subdir,
    resume_config,
    saved_label,
)
from cbdpi.runtime import EXIT_STOPPED, EXIT_WRITE_FAILED, requeue_through_submitit

# hydra.run.dir of a resumed run is the run's own directory (conf/config.yaml), and Hydra's
# bookkeeping of the resume goes to .hydra/resume-<time>, so the original .hydra/ stays intact;
# with resume=auto, the directory Hydra gives the run (hydra.run.dir, or the sweep's job directory).
OmegaConf.register_new_resolver(
    "run_dir", lambda resume, fresh: fresh if resume in (None, "auto") else resume, replace=True
)


def _hydra_subdir(resume, now, output_dir) -> str:
    started = resume == "auto" and os.path.isfile(os.path.join(str(output_dir), ".hydra", "config.yaml"))
    return ".hydra" if resume is None or (resume == "auto" and not started) else f".hydra/resume-{now}"


OmegaConf.register_new_resolver("hydra_subdir", _hydra_subdir, replace=True)
# a short name for a set of overrides (an Optuna trial's directory)
OmegaConf.register_new_resolver("digest", lambda text: hashlib.sha1(str(text).encode()).hexdigest()[:12], replace=True)

CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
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
                    discard_resume_subdir(run_dir, hydra_cfg.output_subdir)  # leave it as it was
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
        summary = train(cfg, run_dir, resume=resuming)
    except (ConfigError, NonFiniteLossError) as err:
        if isinstance(err, ConfigError):  # found while building (the env, memory): leave no directory
            discard_new_directories(hydra_cfg.runtime.output_dir, f"{hydra_cfg.job.name}.log")
            discard_resume_subdir(hydra_cfg.runtime.output_dir, hydra_cfg.output_subdir)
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
    return summary["objective"]  # what a Hydra sweeper optimises (cbdpi.run_dir.evaluation_objective)


def _saved_objective(run_dir: str) -> float | None:
    path = os.path.join(run_dir, "summary.json")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f).get("objective")


if __name__ == "__main__":
    try:  # what can be checked without building anything, before Hydra creates a directory
        check_command_line(sys.argv[1:], CONFIG_DIR)
    except RunFinished as done:  # resume=auto on a finished run: nothing to do, nothing touched
        print(f"cbdpi: {done}", file=sys.stderr)
        sys.exit(0)
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        sys.exit(2)
    main()
