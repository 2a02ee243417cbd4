"""Hydra's joblib launcher with a stop that loses nothing: ``hydra/launcher=parallel``.

Hydra's own (``hydra/launcher=joblib``) runs each job in a loky worker process. A run asked to
stop saves a checkpoint and exits 75 (``cbdpi.process``); joblib takes that exit for an error and
ends the other workers at once, so a run still finishing its update loses everything since its
last checkpoint, and a signal to the Hydra process itself ends the workers without a checkpoint.
Here the end of a run by ``sys.exit`` is a result, not an error:

- a stop, to the Hydra process (SIGINT, SIGTERM, SIGUSR2), to its process group or to a worker,
  ends the multirun: the Hydra process passes it on to every worker as SIGUSR1 (a stop that never
  stops a run at once, though the run may have had the signal itself), and hands out no further
  job; so does a run that exits for any other reason (a non-finite loss, a full disk);
- each run in flight finishes its step, saves a checkpoint and exits; a worker asked to stop
  starts no job after it, and a stop that reaches a worker between two jobs or while its run
  starts is kept for that run (which then stops after one step, with a checkpoint);
- once every job handed out has returned, the multirun exits with the runs' status (75 after a
  stop: the same command continues it, each stopped run from its checkpoint with ``resume=auto``,
  a study's stopped trials queued again), or returns as Hydra's would where every job finished.

A second stop to the Hydra process ends it at once (exit 130), as it does a single run. The
workers are found in Linux's ``/proc``; elsewhere a stop must reach them itself (a terminal's
Ctrl-C reaches the whole process group).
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


def _record_stops_between_jobs() -> None:
    """A worker's initializer: a stop that arrives while no run holds the signals is recorded
    (the run starting then stops after one step; no further job starts) instead of ending the
    worker, which would make loky end its siblings and their runs."""
    for sig in StopRequest.SIGNALS:
        signal.signal(sig, record_stop)


def run_job_until_stopped(idx: int, *job: Any) -> tuple[int, JobReturn | str | int]:
    """One job in a worker: ``(idx, result)``, the result Hydra's ``execute_job``'s, or ``STOPPED``
    for a run that stopped with a checkpoint (exit 75) or a job not started in a worker asked to
    stop, or the exit status of a run that ended the process another way."""
    if stop_received() is not None:
        return idx, STOPPED
    try:
        return idx, execute_job(idx, *job)
    except SystemExit as exit:
        code = exit.code if isinstance(exit.code, int) else 1
        return idx, STOPPED if code == EXIT_STOPPED else code


def loky_workers(pid: int | None = None) -> list[int]:
    """The pids of the loky workers of process ``pid`` (this one by default; Linux ``/proc``:
    elsewhere none are found, and a stop must be sent to the workers as well, as Ctrl-C is)."""
    pids = []
    for children in Path(f"/proc/{pid or os.getpid()}/task").glob("*/children"):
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
    passed on to the workers; a second ends the multirun at once."""

    def __init__(self):
        self.signal, self.passed_on, self._previous = None, False, {}

    def __call__(self, signum, frame):
        if self.signal is not None:
            sys.exit(130)
        self.signal = signum
        log.info("%s: no further job starts; the runs in flight save a checkpoint", signal.Signals(signum).name)
        self.pass_on()

    def pass_on(self) -> None:
        """SIGUSR1 to every worker, once: each run in flight stops with a checkpoint."""
        if self.passed_on:
            return
        self.passed_on = True
        for pid in loky_workers():
            try:
                os.kill(pid, StopRequest.PASSED_ON)
            except ProcessLookupError:
                pass

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in StopRequest.SIGNALS:
                if sig != StopRequest.PASSED_ON:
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
            "Launching %d jobs (n_jobs=%s), sweep output dir: %s", len(job_overrides), joblib_cfg["n_jobs"], sweep_dir
        )
        for idx, overrides in enumerate(job_overrides):
            log.info("\t#%d : %s", initial_job_idx + idx, " ".join(filter_overrides(overrides)))
        state = Singleton.get_state()
        results: dict[int, JobReturn | str | int] = {}
        with _ParentStop() as stop:

            def jobs():
                for idx, overrides in enumerate(job_overrides):
                    if stop.passed_on:  # a signal, or a run that stopped or ended its process
                        return
                    job = (overrides, self.hydra_context, self.config, self.task_function, state)
                    yield delayed(run_job_until_stopped)(initial_job_idx + idx, *job)

            backend = LokyBackend(initializer=_record_stops_between_jobs)
            for idx, result in Parallel(backend=backend, return_as="generator_unordered", **joblib_cfg)(jobs()):
                results[idx] = result
                if not isinstance(result, JobReturn):  # a run stopped or ended its process: so do the others
                    stop.pass_on()
        returned = sum(isinstance(r, JobReturn) for r in results.values())
        if returned < len(job_overrides):  # a stop, or a run that ended its process: not every job ran
            codes = [r for r in results.values() if not isinstance(r, JobReturn) and r != STOPPED]
            log.info(
                "stopped: %d of this launch's %d jobs returned, %d stopped or not started%s; the same command continues them",
                returned,
                len(job_overrides),
                len(job_overrides) - returned,
                f", a run exited with status {codes[0]}" if codes else "",
            )
            sys.exit(codes[0] if codes else EXIT_STOPPED)
        return [results[initial_job_idx + i] for i in range(len(job_overrides))]
