"""Hydra's joblib launcher with a stop that loses nothing: ``hydra/launcher=parallel``.

Hydra's own (``hydra/launcher=joblib``) runs each job in a loky worker process. A run asked to
stop saves a checkpoint and exits 75 (``cbdpi.process``); joblib takes that exit for an error and
ends the other workers at once, so a run still finishing its update loses everything since its
last checkpoint, and a signal to the Hydra process itself ends the workers without a checkpoint.
Here a stop is a result, not an error:

- a signal to the Hydra process (SIGTERM, SIGUSR2; Ctrl-C reaches every process of the terminal's
  group by itself) is passed to the workers, and no further job is handed out;
- a worker asked to stop, by that or directly, lets its run save and exit, returns ``STOPPED``
  and starts no job after it, even between two jobs (a signal then is only recorded);
- once every job handed out has returned, the multirun exits 75: the same command continues it,
  each stopped run from its checkpoint (``resume=auto``), a study's stopped trials queued again.

A second signal to the Hydra process stops at once (exit 130), as it does a single run.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, configure_log, filter_overrides, setup_globals
from hydra_plugins.hydra_joblib_launcher._core import execute_job, process_joblib_cfg
from hydra_plugins.hydra_joblib_launcher.joblib_launcher import JoblibLauncher
from joblib import Parallel, delayed
from joblib._parallel_backends import LokyBackend

from cbdpi.process import EXIT_STOPPED, StopRequest, record_stop, stop_received

log = logging.getLogger(__name__)

STOPPED = "stopped"  # a job's result when its run stopped with a checkpoint, or never started
FORWARDED = (signal.SIGTERM, signal.SIGUSR2)  # SIGINT (Ctrl-C) reaches the workers from the terminal


def _record_stops_between_jobs() -> None:
    """A worker's initializer: a stop that arrives while no run holds the signals is recorded
    (the worker then starts no job) instead of ending the worker, which would make loky end its
    siblings and their runs."""
    for sig in StopRequest.SIGNALS:
        signal.signal(sig, record_stop)


def run_job_until_stopped(*job: Any) -> JobReturn | str:
    """One job in a worker: Hydra's ``execute_job``, with a stop (the run's exit 75) returned as
    ``STOPPED``; in a worker that was asked to stop, ``STOPPED`` without starting the job."""
    if stop_received() is not None:
        return STOPPED
    try:
        return execute_job(*job)
    except SystemExit as exit:
        if exit.code == EXIT_STOPPED:
            return STOPPED
        raise


def _loky_workers() -> list[int]:
    """The pids of this process's loky workers (Linux ``/proc``; elsewhere none are found, and a
    stop must be sent to the workers as well, as Ctrl-C is)."""
    pids = []
    for children in Path(f"/proc/{os.getpid()}/task").glob("*/children"):
        for pid in children.read_text().split():
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:  # ended meanwhile
                continue
            if b"popen_loky_posix" in cmdline:
                pids.append(int(pid))
    return pids


class _ParentStop:
    """The Hydra process's signal handlers while its jobs run: the first stop is recorded and
    passed to the workers; a second ends the multirun at once."""

    def __init__(self):
        self.signal, self._previous = None, {}

    def __call__(self, signum, frame):
        if self.signal is not None:
            sys.exit(130)
        self.signal = signum
        log.info("%s: no further job starts; the runs in flight save a checkpoint", signal.Signals(signum).name)
        if signum in FORWARDED:
            for pid in _loky_workers():
                try:
                    os.kill(pid, signum)
                except ProcessLookupError:
                    pass

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in StopRequest.SIGNALS:
                self._previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class ParallelLauncher(JoblibLauncher):
    """``hydra/launcher=parallel``: Hydra's joblib launcher (the same settings, ``n_jobs`` runs
    at a time on this machine), whose stop lets every run in flight save (the module's text)."""

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        setup_globals()
        assert self.config is not None and self.task_function is not None and self.hydra_context is not None
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        joblib_cfg = dict(self.joblib)
        joblib_cfg.pop("backend", None)  # loky: Hydra's jobs cannot share one process's threads
        process_joblib_cfg(joblib_cfg)
        log.info(
            "Launching %d jobs, %s at a time, sweep output dir: %s", len(job_overrides), joblib_cfg["n_jobs"], sweep_dir
        )
        for idx, overrides in enumerate(job_overrides):
            log.info("\t#%d : %s", initial_job_idx + idx, " ".join(filter_overrides(overrides)))
        state = Singleton.get_state()
        with _ParentStop() as stop:

            def jobs():
                for idx, overrides in enumerate(job_overrides):
                    if stop.signal is not None:
                        return
                    job = (initial_job_idx + idx, overrides, self.hydra_context, self.config, self.task_function, state)
                    yield delayed(run_job_until_stopped)(*job)

            backend = LokyBackend(initializer=_record_stops_between_jobs)
            results = Parallel(backend=backend, **joblib_cfg)(jobs())
        stopped = sum(r == STOPPED for r in results)
        if stop.signal is not None or stopped:
            log.info(
                "stopped: %d of %d jobs finished, %d stopped or not started; the same command continues them",
                len(results) - stopped,
                len(job_overrides),
                len(job_overrides) - len(results) + stopped,
            )
            sys.exit(EXIT_STOPPED)
        return results
