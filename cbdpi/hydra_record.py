"""Hydra's record of a continuation's command line: ``<run dir>/.hydra/resume-<time>/``, with
the overrides it was given (``overrides.yaml``) and the configuration it trains with
(``config.yaml``), beside the run's own ``.hydra/``. Written by the continued run once it is built
and restored (a hook's ``on_start``), where Hydra would write it before the run starts: so a
continuation refused while building (an unreadable checkpoint, one of another configuration)
leaves the run's directory as it was."""

from __future__ import annotations

import datetime
import os

from omegaconf import OmegaConf

from cbdpi.hooks import Hook


class ContinuationRecord(Hook):
    def __init__(self, overrides: list[str]):
        self.overrides = list(overrides)

    def on_start(self, run) -> None:
        folder = os.path.join(run.run_dir, ".hydra", f"resume-{datetime.datetime.now():%Y-%m-%d_%H-%M-%S}")
        os.makedirs(folder, exist_ok=True)
        OmegaConf.save(OmegaConf.create(self.overrides), os.path.join(folder, "overrides.yaml"))
        OmegaConf.save(run.cfg, os.path.join(folder, "config.yaml"))
