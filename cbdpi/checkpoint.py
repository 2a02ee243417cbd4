"""Checkpoints that a crash cannot corrupt, and what a run needs to resume exactly.

Layout under the run directory::

    checkpoints/
        LATEST                  # the name of the newest complete checkpoint (renamed into place)
        000050000/state.pt      # networks, optimisers, counters, RNG states, env state, summary,
                                # and the replay buffer's state without its rows (writer cursor,
                                # sampler, number of rows, capacity)
        000050000/replay_rows/  # the buffer's filled rows [0, len), a memory-mapped TensorDict

A checkpoint is written into a fresh folder, then ``LATEST`` is switched to it with an atomic
rename, then older folders are deleted: a process killed at any moment leaves ``LATEST`` naming a
complete checkpoint.

Only the filled rows of the buffer are written, so a checkpoint grows with the data collected, not
with ``replay_buffer.capacity`` (TorchRL's ``ReplayBuffer.dumps`` writes the whole preallocated
storage: 77 MB for 5k Pendulum frames in a 1M buffer). A buffer that has wrapped around is full:
all its rows are written, and the writer's cursor says where the next one goes. Checkpoints in the
earlier layout (a ``replay_buffer/`` folder written by ``ReplayBuffer.dumps``) still load, through
``ReplayBuffer.loads``.
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import time

import numpy as np
import torch
from tensordict import TensorDict

from cbdpi.errors import ConfigError, first_line

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None

CHECKPOINT_DIR = "checkpoints"
LATEST = "LATEST"
STATE_FILE = "state.pt"
BUFFER_ROWS_DIR = "replay_rows"
BUFFER_STATE = "replay_buffer"  # its key in state.pt
LEGACY_BUFFER_DIR = "replay_buffer"  # ReplayBuffer.dumps, the layout before replay_rows/
LOCK_FILE = "run.lock"  # held (flock) by the process training the run; holds its pid


def rng_state() -> dict:
    """Every global random generator a run draws from (env generators are saved with the env)."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(run_dir: str, state: dict, replay_buffer=None) -> str:
    """Write ``state`` (anything ``torch.save`` takes) and the replay buffer as the newest
    checkpoint; returns its folder."""
    root = os.path.join(run_dir, CHECKPOINT_DIR)
    os.makedirs(root, exist_ok=True)
    name, copy = f"{state['frames']:09d}", 1
    while os.path.exists(os.path.join(root, name)):  # never overwrite the folder LATEST may name
        name, copy = f"{state['frames']:09d}_{copy}", copy + 1
    folder = os.path.join(root, name)
    staging = folder + ".partial"
    shutil.rmtree(staging, ignore_errors=True)
    os.makedirs(staging)
    if replay_buffer is not None:
        state = {**state, BUFFER_STATE: save_buffer_rows(replay_buffer, os.path.join(staging, BUFFER_ROWS_DIR))}
    torch.save(state, os.path.join(staging, STATE_FILE))
    _fsync_tree(staging)
    os.replace(staging, folder)
    pointer = os.path.join(root, LATEST)
    with open(pointer + ".tmp", "w") as f:
        f.write(name + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(pointer + ".tmp", pointer)
    for entry in os.listdir(root):  # older checkpoints and leftovers of interrupted writes
        if entry not in (name, LATEST):
            path = os.path.join(root, entry)
            shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)
    return folder


def save_buffer_rows(replay_buffer, folder: str) -> dict:
    """Write the filled rows of ``replay_buffer``'s storage to ``folder`` (TensorDict's memmap
    format, one file per entry) and return the rest of its state: TorchRL's ``state_dict`` of
    the buffer without the storage, the number of rows and the capacity."""
    storage = replay_buffer.storage
    state = {key: value for key, value in replay_buffer.state_dict().items() if key != "_storage"}
    rows = len(storage)
    if rows:
        # a slice of the storage: only these rows are copied, straight from RAM or from the live
        # memory-mapped files to the checkpoint's files
        storage._storage[:rows].memmap(folder, copy_existing=True)
    return {**state, "rows": rows, "capacity": storage.max_size}


def load_buffer_rows(replay_buffer, folder: str, state: dict) -> None:
    """Put the rows written by ``save_buffer_rows`` back into a freshly built, empty
    ``replay_buffer`` of the same capacity, with its writer cursor, sampler and other state."""
    storage = replay_buffer.storage
    if state["capacity"] != storage.max_size:
        raise ValueError(f"the checkpoint's buffer holds {state['capacity']} rows, this one {storage.max_size}")
    rows = state["rows"]
    if rows:
        saved = TensorDict.load_memmap(folder)
        storage._init(saved[0])  # allocates the whole capacity, as a first write would
        storage._storage[:rows] = saved
        storage._len = rows
    # TorchRL's ReplayBuffer.load_state_dict without the storage; the batch size and prefetching
    # come from the configuration the buffer was built with, like its capacity
    replay_buffer.sampler.load_state_dict(state["_sampler"])
    replay_buffer.writer.load_state_dict(state["_writer"])
    replay_buffer.transform.load_state_dict(state["_transforms"])
    if state.get("_rng") is not None:
        rng_state, device = state["_rng"]
        generator = torch.Generator(device=device)
        generator.set_state(rng_state)
        replay_buffer.set_rng(generator)


def _fsync_tree(folder: str) -> None:
    for dirpath, _, files in os.walk(folder):
        for file in files:
            with open(os.path.join(dirpath, file), "rb") as f:
                os.fsync(f.fileno())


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


def load_checkpoint(run_dir: str, replay_buffer=None, setting: str | None = None) -> dict:
    """The state of a run's newest checkpoint (and its replay buffer loaded into
    ``replay_buffer``); a ``ConfigError`` naming ``setting`` (default ``resume=<run_dir>``) where
    it is unreadable, and ``resume`` where there is none."""
    setting = setting or f"resume={run_dir!r}"
    folder = latest_checkpoint(run_dir)
    if folder is None:
        raise no_checkpoint_error(run_dir)
    try:
        state = torch.load(os.path.join(folder, STATE_FILE), map_location="cpu", weights_only=False)
        buffer_state = state.pop(BUFFER_STATE, None) if isinstance(state, dict) else None
        if replay_buffer is not None and buffer_state is not None:
            load_buffer_rows(replay_buffer, os.path.join(folder, BUFFER_ROWS_DIR), buffer_state)
        elif replay_buffer is not None and os.path.isdir(os.path.join(folder, LEGACY_BUFFER_DIR)):
            replay_buffer.loads(os.path.join(folder, LEGACY_BUFFER_DIR))
    except Exception as err:  # truncated zip, bad pickle, missing buffer files: all "corrupt"
        raise ConfigError(f"{setting}: the checkpoint {folder} is unreadable ({first_line(err)})") from None
    if not isinstance(state, dict) or "frames" not in state:
        raise ConfigError(f"{setting}: {folder} is not a cbdpi checkpoint")
    return state


def rewind_csv_logs(log_dir: str, frames: int) -> None:
    """Drop the CSV log rows a killed run wrote after its last checkpoint (steps > ``frames``), so
    that a resumed run's logs read as one run. TorchRL's ``CSVLogger`` appends to these files."""
    for dirpath, _, files in os.walk(log_dir):
        for file in files:
            if not file.endswith(".csv"):
                continue
            path = os.path.join(dirpath, file)
            with open(path) as f:
                lines = f.readlines()
            kept = [line for line in lines if not _after(line, frames)]
            if len(kept) != len(lines):
                with open(path + ".tmp", "w") as f:
                    f.writelines(kept)
                os.replace(path + ".tmp", path)


def _after(line: str, frames: int) -> bool:
    if not line.endswith("\n"):  # the last row, half written when the process died
        return True
    try:
        return float(line.split(",", 1)[0]) > frames
    except ValueError:  # a header
        return False
