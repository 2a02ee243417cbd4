"""The lock a process holds on a run directory while it trains the run there (``flock``, released
by the kernel when the process dies, so a killed run leaves nothing to clean up)."""

from __future__ import annotations

import contextlib
import os
import time

from cbdpi.errors import ConfigError

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None

LOCK_FILE = "run.lock"  # held (flock) by the process training the run; holds its pid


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
