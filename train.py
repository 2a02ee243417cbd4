"""Continuous BDPI training: ``python train.py env=BipedalWalker-v3 critics=16``.

Hydra's entry point: composes the configuration, checks it, and hands it to ``cbdpi.run.Run``
(the training loop); the algorithm lives in ``cbdpi/algo/``.
``python train.py resume=<run dir>`` continues a run from its last checkpoint.
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from cbdpi.config import discard_new_directories
from cbdpi.errors import ConfigError, NonFiniteLossError
from cbdpi.validation import check_command_line, resume_config

# hydra.run.dir of a resumed run is the run's own directory (conf/config.yaml), and Hydra's
# bookkeeping of the resume goes to .hydra/resume-<time>, so the original .hydra/ stays intact.
OmegaConf.register_new_resolver("run_dir", lambda resume, fresh: fresh if resume is None else resume, replace=True)
OmegaConf.register_new_resolver(
    "hydra_subdir", lambda resume, now: ".hydra" if resume is None else f".hydra/resume-{now}", replace=True
)

CONFIG_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from cbdpi.run import EXIT_STOPPED, train  # torch and TorchRL load here, after the command line's check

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
