"""Hyper-parameter studies that continue where they stopped: Hydra's Optuna sweeper, with
``n_trials`` counted over the whole stored study instead of per launch.

``hydra-optuna-sweeper`` runs ``n_trials`` new trials at every launch, and a trial that was
running when the sweep stopped (Ctrl-C, SIGTERM, a lost machine) stays ``RUNNING`` in the storage
for ever: a relaunch would lose it and run more trials than asked. ``ContinuingOptunaSweeper`` (a Hydra plugin: Hydra instantiates sweepers from its ``hydra_plugins`` namespace only)
first marks each such trial failed and queues its parameters again (its run directory, named
after its overrides, holds its checkpoint, so ``resume=auto`` continues it), then runs only the
trials the study still lacks to reach ``n_trials`` complete ones. The study lives in the sweep's
SQLite file (conf/search/), which only the sweeping process writes: trials that run in parallel
(``hydra/launcher=joblib``) report through it, one at a time.
"""

from __future__ import annotations

import logging
import os

import numpy as np
from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper

log = logging.getLogger("cbdpi")


class ContinuingOptunaSweeper(OptunaSweeper):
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
        return super().sweep(arguments)

    def _trials_to_go(self, storage: str, study_name: str, n_trials: int) -> int:
        import optuna
        from optuna.trial import TrialState

        self.complete = 0
        try:
            study = optuna.load_study(study_name=study_name, storage=storage)
        except KeyError:  # a new study
            return n_trials
        trials = study.get_trials(deepcopy=False)
        self.complete = sum(t.state == TrialState.COMPLETE for t in trials)
        stale = [t for t in trials if t.state in (TrialState.RUNNING, TrialState.WAITING) and t.params]
        # a relaunch's sampler starts from its configured seed: without this it would draw the
        # study's first parameters again (the same trial twice); seeded by the study's size instead
        for sampler in (self.sweeper.sampler, getattr(self.sweeper.sampler, "_random_sampler", None)):
            if hasattr(sampler, "_rng"):
                sampler._rng = np.random.RandomState(len(trials))
        for trial in stale:  # stopped mid-run: run the same parameters again (their run continues)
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
