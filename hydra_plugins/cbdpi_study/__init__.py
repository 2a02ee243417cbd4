"""Hyper-parameter studies that continue where they stopped and decide by several seeds: Hydra's
Optuna sweeper (``hydra/sweeper=cbdpi_study``), with ``n_trials`` counted over the whole stored
study, every trial run on the same ``seeds``, and compute as an optional second objective.

- **Several seeds per trial.** One seed's spread at a study's budget is as large as the
  differences between settings, so each trial runs every seed of ``hydra.sweeper.seeds`` (one job
  per seed, ``<trial dir>/seed_<n>``, all through the configured launcher) and its objective is
  the mean of their objectives (each run's area under its evaluation curve). The trial's
  ``trial.json`` keeps each seed's value.
- **Return against compute.** With ``direction: [maximize, minimize]`` the second objective is
  GFLOPs per env step (``cbdpi.cost``: counted, the same on every machine and beside any other
  job), so the study holds a Pareto front; ``direction: maximize`` is a single-objective study.
- **Continuing.** ``hydra-optuna-sweeper`` runs ``n_trials`` new trials at every launch, and a
  trial that was running when the sweep stopped (Ctrl-C, SIGTERM, a lost machine) stays
  ``RUNNING`` in the storage for ever. ``ContinuingOptunaSweeper`` first marks each such trial
  failed and queues its parameters again (its seeds' directories, named after its overrides, hold
  their checkpoints, so ``resume=auto`` continues them), then runs only the trials the study still
  lacks to reach ``n_trials`` complete ones. The study lives in the sweep's SQLite file
  (conf/search/), which only the sweeping process writes.

A Hydra plugin: Hydra instantiates sweepers from its ``hydra_plugins`` namespace only.
"""

# no ``from __future__ import annotations``: the sweeper's config is a dataclass OmegaConf reads
# the types of, in a module Hydra's plugin scan loads outside sys.modules
import json
import logging
import os
import statistics
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn, JobStatus

from cbdpi.study import TRIAL_FILE, check_seeds  # TRIAL_FILE: in each trial's directory, its seeds' values

log = logging.getLogger("cbdpi")


try:  # the sweeper needs the [study] extra; without it, training works and this plugin is absent
    import numpy as np
    from hydra_plugins.hydra_optuna_sweeper._impl import create_params_from_overrides
    from hydra_plugins.hydra_optuna_sweeper.config import OptunaSweeperConf
    from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper
except ImportError:  # pragma: no cover - exercised by an install without the extra
    OptunaSweeper = None


def trial_return(returns: list[JobReturn], overrides, seeds: list[int], objectives: int) -> JobReturn:
    """One trial's result from its seeds' job results: the mean of their objectives, and with two
    objectives its GFLOPs per env step; failed (with the first seed's error) if any seed failed
    or evaluated nothing."""
    first = returns[0]
    trial = JobReturn(overrides=list(overrides), cfg=first.cfg, hydra_cfg=first.hydra_cfg, task_name=first.task_name)
    # the trial's directory holds its seeds' (hydra.sweep.subdir: trial_<digest>/seed_<n>)
    trial.working_dir = os.path.dirname(str(first.hydra_cfg.hydra.runtime.output_dir))
    failed = [r for r in returns if r.status != JobStatus.COMPLETED]
    values = [r.return_value for r in returns if r.status == JobStatus.COMPLETED]
    if failed or any(v is None for v in values):
        trial.status = JobStatus.FAILED
        trial.return_value = (
            failed[0]._return_value if failed else ValueError(f"a seed of {list(overrides)} evaluated nothing")
        )
        return trial
    record: dict[str, Any] = {
        "overrides": list(overrides),
        "seeds": dict(zip(map(str, seeds), values)),
        "objective": statistics.fmean(values),
    }
    result: Any = record["objective"]
    if objectives == 2:
        from cbdpi.cost import env_step_flops

        record["env_step_gflops"] = env_step_flops(first.cfg)["env_step_flops"] / 1e9
        result = [record["objective"], record["env_step_gflops"]]
    with open(os.path.join(trial.working_dir, TRIAL_FILE), "w") as f:
        json.dump(record, f)
    trial.status, trial.return_value = JobStatus.COMPLETED, result
    return trial


class SeedsLauncher:
    """A launcher that runs each trial's overrides once per seed through ``launcher`` and answers
    one result per trial (``trial_return``)."""

    def __init__(self, launcher, seeds: list[int], objectives: int):
        self.launcher, self.seeds, self.objectives = launcher, list(seeds), objectives

    def launch(self, job_overrides, initial_job_idx: int) -> list[JobReturn]:
        k = len(self.seeds)
        jobs = [(*overrides, f"seed={seed}") for overrides in job_overrides for seed in self.seeds]
        returns = self.launcher.launch(jobs, initial_job_idx=initial_job_idx * k)
        return [
            trial_return(returns[i * k : (i + 1) * k], overrides, self.seeds, self.objectives)
            for i, overrides in enumerate(job_overrides)
        ]


if OptunaSweeper is not None:

    @dataclass
    class StudySweeperConf(OptunaSweeperConf):
        _target_: str = "hydra_plugins.cbdpi_study.ContinuingOptunaSweeper"
        seeds: list[int] = field(default_factory=lambda: [0])  # every trial runs each of them

    ConfigStore.instance().store(group="hydra/sweeper", name="cbdpi_study", node=StudySweeperConf, provider="cbdpi")

    class ContinuingOptunaSweeper(OptunaSweeper):
        def __init__(self, seeds=(0,), **kwargs):
            super().__init__(**kwargs)
            self.seeds = check_seeds(seeds)  # train.py checks a command line's before Hydra starts

        def setup(self, *, hydra_context, task_function, config) -> None:
            super().setup(hydra_context=hydra_context, task_function=task_function, config=config)
            objectives = len(self.sweeper._get_directions())
            self.sweeper.launcher = SeedsLauncher(self.sweeper.launcher, self.seeds, objectives)

        def sweep(self, arguments):
            impl = self.sweeper
            if isinstance(impl.storage, str) and impl.storage.startswith("sqlite:///"):
                # the study's file is in the sweep's directory, which Hydra makes only for the first job
                os.makedirs(os.path.dirname(os.path.abspath(impl.storage[len("sqlite:///") :])), exist_ok=True)
            if impl.storage is not None and impl.study_name is not None:
                impl.n_trials = self._trials_to_go(impl.storage, impl.study_name, impl.n_trials)
            if impl.n_trials <= 0:
                log.info("study %s: %d trials complete, nothing to run", impl.study_name, self.complete)
                return None
            # a setting fixed on the command line leaves the search space before the sampler sees
            # it (the grid sampler refuses the continuous ranges of the settings a grid fixes)
            _, fixed = create_params_from_overrides(list(arguments))
            if impl.params is not None:
                impl.params = {k: v for k, v in impl.params.items() if k not in fixed}
            return super().sweep(arguments)

        def _trials_to_go(self, storage: str, study_name: str, n_trials: int) -> int:
            import optuna
            from optuna.trial import TrialState

            self.complete = 0
            try:
                study = optuna.load_study(study_name=study_name, storage=storage)
                trials = study.get_trials(deepcopy=False)
            except KeyError:  # a new study
                study, trials = None, []
            # the sampler is seeded by the study's size: a new study draws the same trials on every
            # machine, and a relaunch does not draw the study's first parameters again (the same
            # trial twice), as a sampler seeded in its config would (the grid sampler takes no seed)
            for sampler in (self.sweeper.sampler, getattr(self.sweeper.sampler, "_random_sampler", None)):
                if hasattr(sampler, "_rng"):
                    sampler._rng = np.random.RandomState(len(trials))
            if study is None:
                return n_trials
            self.complete = sum(t.state == TrialState.COMPLETE for t in trials)
            stale = [t for t in trials if t.state in (TrialState.RUNNING, TrialState.WAITING) and t.params]
            for trial in stale:  # stopped mid-run: run the same parameters again (their runs continue)
                if trial.state == TrialState.RUNNING:
                    study._storage.set_trial_state(trial._trial_id, TrialState.FAIL)
                study.enqueue_trial(trial.params)
            log.info(
                "study %s: %d of %d trials complete, %d stopped mid-run queued again",
                study_name,
                self.complete,
                n_trials,
                len(stale),
            )
            return n_trials - self.complete
