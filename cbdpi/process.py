"""What a run needs of its process: the signals that stop it cleanly, its exit status after a
stop, and the version of the code it runs (written into its log and summary)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading

# Exit status of a run stopped by a signal after it saved a clean checkpoint: EX_TEMPFAIL of
# sysexits.h ("temporary failure, try again": resume it). 0 means finished, 2 a configuration
# error, 130 stopped at once by a second signal without a new checkpoint.
EXIT_STOPPED = 75
# Exit status of a run whose checkpoint the disk refused (full, a file-size limit): EX_IOERR of
# sysexits.h. The checkpoints written before are intact; resume once there is room.
EXIT_WRITE_FAILED = 74
# The first signal to stop this process received, run or not: a worker process that runs one job
# after another (hydra/launcher=parallel) starts none after it.
_received: int | None = None


def stop_received() -> int | None:
    """The signal number of the first stop this process was asked for, or None."""
    return _received


def record_stop(signum, frame=None) -> None:
    """A signal handler that only records the stop: a launcher's worker between two jobs (the
    run it starts next stops at once, with a checkpoint)."""
    global _received
    if _received is None:
        _received = signum


class StopRequest:
    """Ctrl-C (SIGINT), SIGTERM (``kill``, a cluster's time limit) or SIGUSR2 (what SLURM sends
    submitit jobs ahead of their time limit) asks the run to stop: it finishes the env step and
    update under way, saves a checkpoint, then exits with ``EXIT_STOPPED``, so a checkpoint never
    holds half an update. A second signal stops at once (the last checkpoint is kept). SIGUSR1
    asks the same but never stops at once: it is how a launcher passes a stop on to its runs
    (hydra/launcher=parallel), which may have had the signal already (a signal to their process
    group reaches them and the launcher both)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR2, signal.SIGUSR1)
    PASSED_ON = signal.SIGUSR1

    def __init__(self):
        self.signal = None  # the first stop
        self._direct = None  # the first stop not passed on: a second one stops at once
        self._previous = {}

    def __call__(self, signum, frame):
        # A passed-on stop and the signal it passes on may arrive in either order (Python runs
        # the handlers of signals pending together in the order of their numbers).
        if signum != self.PASSED_ON:
            if self._direct is not None:
                raise KeyboardInterrupt
            self._direct = signum
        if self.signal is None:
            self.signal = signum
            record_stop(signum)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self)
            if self._previous[signal.SIGTERM] is record_stop:  # a launcher's worker, stopped while this run started
                self.signal = stop_received()
                self._direct = self.signal if self.signal != self.PASSED_ON else None
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def requeue_through_submitit(stopped_by: str | None) -> None:
    """Under submitit, hand a stop by its preemption signal (USR2: what SLURM sends ahead of a time
    limit or a preemption, ``--signal=USR2@<signal_delay_s>``) to submitit's own handler, once the
    run has saved its checkpoint: submitit asks the launcher for the job to resubmit
    (hydra-submitit-launcher's ``checkpoint``: the same job, with its overrides), requeues it
    (``scontrol requeue``; the local executor restarts it) and exits. The requeued job must
    continue from the checkpoint, so train.py calls this for ``resume=auto`` jobs only. Returns
    where no submitit handler is installed (not a submitit job, or another signal)."""
    try:
        from submitit.core.job_environment import JobEnvironment, SignalHandler
    except ImportError:
        return
    preempt = JobEnvironment._usr_sig()
    handler = signal.getsignal(preempt)  # StopRequest has put submitit's back
    if stopped_by == preempt.name and isinstance(getattr(handler, "__self__", None), SignalHandler):
        handler(preempt, None)  # exits the process (requeued), or raises UncompletedJobError for submitit


def code_version() -> str | None:
    """The git commit of the cbdpi code this process runs, with ``+dirty`` where tracked files
    differ from it; None where cbdpi is not run from a git checkout (e.g. installed from a wheel)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.exists(os.path.join(root, ".git")):  # a directory or, in a worktree, a file
        return None
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}  # GIT_DIR would name another repository

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=10, env=env)

    try:
        commit, status = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.TimeoutExpired):  # no git on this machine
        return None
    if commit.returncode != 0 or status.returncode != 0:
        return None
    return commit.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
