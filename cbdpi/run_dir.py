"""A run directory's bookkeeping, without loading anything: the pointer to its newest
checkpoint and that checkpoint's frame count, the lock held by the process training it, and the
checks a command line gets before a run starts or resumes there. Free of torch, so that
``train.py`` answers a bad command line before torch loads; ``cbdpi.checkpoint`` writes and
reads the checkpoints themselves."""

from __future__ import annotations

import contextlib
import os
import time

from cbdpi.errors import ConfigError

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None

CHECKPOINT_DIR = "checkpoints"
LATEST = "LATEST"  # the file naming the newest complete checkpoint (cbdpi.checkpoint's layout)
LOCK_FILE = "run.lock"  # held (flock) by the process training the run; holds its pid


def latest_checkpoint(run_dir: str) -> str | None:
    """The folder of the newest complete checkpoint of a run, or None."""
    pointer = os.path.join(run_dir, CHECKPOINT_DIR, LATEST)
    if not os.path.isfile(pointer):
        return None
    with open(pointer) as f:
        folder = os.path.join(run_dir, CHECKPOINT_DIR, f.read().strip())
    return folder if os.path.isdir(folder) else None


@contextlib.contextmanager
def run_lock(run_dir: str, setting: str):
    """Hold the run directory's lock while a process trains it: a second process resuming (or
    starting) the same run would write the same checkpoints, buffer and logs. The kernel releases
    the lock when the process dies, so a killed run leaves nothing to clean up. A ``ConfigError``
    naming ``setting`` where another process holds it."""
    if fcntl is None:
        yield
        return
    os.makedirs(run_dir, exist_ok=True)
    fd = os.open(os.path.join(run_dir, LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        for attempt in range(20):  # a check of running_pid holds a shared lock for an instant
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if attempt == 19:
                    raise in_flight_error(run_dir, setting, _read_pid(fd)) from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock


def running_pid(run_dir: str) -> int | None:
    """The pid of the process training the run in ``run_dir`` now (0 where it is unknown), or
    None where none is."""
    path = os.path.join(run_dir, LOCK_FILE)
    if fcntl is None or not os.path.isfile(path):
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return None
    except BlockingIOError:
        return _read_pid(fd)
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int:
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else 0


def in_flight_error(run_dir: str, setting: str, pid: int) -> ConfigError:
    who = f"process {pid}" if pid else "another process"
    return ConfigError(f"{setting}: {who} is training the run in {run_dir} now; stop it first")


def check_not_in_flight(run_dir: str, setting: str) -> None:
    pid = running_pid(run_dir)
    if pid is not None:
        raise in_flight_error(run_dir, setting, pid)


def check_fresh_run_dir(run_dir: str) -> None:
    """A new run must not start in the directory of another: its logs would be appended to that
    run's and its checkpoints mixed with them."""
    setting = f"hydra.run.dir={run_dir!r}"
    check_not_in_flight(run_dir, setting)
    if latest_checkpoint(run_dir) is not None:
        frames = checkpoint_frames(run_dir)
        at = f" at {frames} frames" if frames is not None else ""
        raise ConfigError(
            f"{setting}: a run with a checkpoint{at} is there; continue it with resume={run_dir}, "
            "or give the new run another directory"
        )


def no_checkpoint_error(run_dir: str) -> ConfigError:
    return ConfigError(f"resume={run_dir!r}: no checkpoint there (expected {CHECKPOINT_DIR}/{LATEST})")


def finished_error(run_dir: str, frames: int, total_frames: int) -> ConfigError:
    return ConfigError(
        f"resume={run_dir!r}: this run already finished ({frames} of {total_frames} frames); "
        "pass collector.total_frames=<more> to extend it"
    )


def checkpoint_frames(run_dir: str) -> int | None:
    """The frame count of a run's newest checkpoint, read from its folder's name (nothing is
    loaded); None where the run has no checkpoint."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        return None
    frames = os.path.basename(folder).split("_")[0]
    return int(frames) if frames.isdigit() else None


def check_resumable(run_dir: str, total_frames: int) -> None:
    """What resuming needs that is cheap to check before anything is built: a checkpoint and
    frames left to run."""
    if latest_checkpoint(run_dir) is None:
        raise no_checkpoint_error(run_dir)
    check_not_in_flight(run_dir, f"resume={run_dir!r}")
    frames = checkpoint_frames(run_dir)
    if frames is not None and frames >= total_frames:
        raise finished_error(run_dir, frames, total_frames)


class RunFinished(Exception):
    """``resume=auto`` found a finished run in the directory: nothing to train (not an error)."""


def auto_resume_action(run_dir: str) -> str:
    """What ``resume=auto`` does in ``run_dir``: ``"start"`` where there is no checkpoint (a
    new directory, or an attempt that saved none), else ``"continue"`` (see ``check_unfinished``)."""
    check_not_in_flight(run_dir, f"resume=auto ({run_dir})")
    return "start" if latest_checkpoint(run_dir) is None else "continue"


def check_unfinished(run_dir: str, total_frames: int) -> None:
    """Raise ``RunFinished`` (one line saying so) where the run's checkpoint has ``total_frames``
    or more."""
    frames = checkpoint_frames(run_dir)
    if frames is not None and frames >= total_frames:
        raise RunFinished(
            f"{run_dir}: finished ({frames} of {total_frames} frames), nothing to train; "
            "pass collector.total_frames=<more> to extend it"
        )


def evaluation_objective(eval_returns) -> float | None:
    """The value a hyper-parameter study maximises: the mean of a run's evaluation returns, the
    area under its evaluation curve per evaluation. It rewards learning early as well as
    learning well (the sample efficiency the paper claims), and averages over several
    evaluations, which one last evaluation would not. None where nothing was evaluated."""
    values = [value for _, value in eval_returns if value is not None]
    return sum(values) / len(values) if values else None
