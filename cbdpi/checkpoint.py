"""Checkpoints that a crash cannot corrupt, and what a run needs to resume exactly.

Layout under the run directory::

    checkpoints/
        LATEST                  # the name of the newest complete checkpoint (renamed into place)
        000050000/state.pt      # networks, optimisers, counters, RNG states, env state, summary
        000050000/replay_buffer # TorchRL's ``ReplayBuffer.dumps`` (storage, sampler, writer)

A checkpoint is written into a fresh folder, then ``LATEST`` is switched to it with an atomic
rename, then older folders are deleted: a process killed at any moment leaves ``LATEST`` naming a
complete checkpoint.
"""

from __future__ import annotations

import os
import random
import shutil

import numpy as np
import torch

from cbdpi.errors import ConfigError

CHECKPOINT_DIR = "checkpoints"
LATEST = "LATEST"
STATE_FILE = "state.pt"
BUFFER_DIR = "replay_buffer"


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
    torch.save(state, os.path.join(staging, STATE_FILE))
    if replay_buffer is not None:
        replay_buffer.dumps(os.path.join(staging, BUFFER_DIR))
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


def no_checkpoint_error(run_dir: str) -> ConfigError:
    return ConfigError(f"resume={run_dir!r}: no checkpoint there (expected {CHECKPOINT_DIR}/{LATEST})")


def finished_error(run_dir: str, frames: int, total_frames: int) -> ConfigError:
    return ConfigError(
        f"resume={run_dir!r}: this run already finished ({frames} of {total_frames} frames); "
        "pass collector.total_frames=<more> to extend it"
    )


def check_resumable(run_dir: str, total_frames: int) -> None:
    """What resuming needs that is cheap to check before anything is built: a checkpoint (its
    folder is named after its frame count) and frames left to run."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        raise no_checkpoint_error(run_dir)
    frames = os.path.basename(folder).split("_")[0]
    if frames.isdigit() and int(frames) >= total_frames:
        raise finished_error(run_dir, int(frames), total_frames)


def load_checkpoint(run_dir: str, replay_buffer=None) -> dict:
    """The state of a run's newest checkpoint (and its replay buffer loaded into
    ``replay_buffer``); a ``ConfigError`` naming ``resume`` where there is none or it is unreadable."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        raise no_checkpoint_error(run_dir)
    try:
        state = torch.load(os.path.join(folder, STATE_FILE), map_location="cpu", weights_only=False)
        if replay_buffer is not None and os.path.isdir(os.path.join(folder, BUFFER_DIR)):
            replay_buffer.loads(os.path.join(folder, BUFFER_DIR))
    except Exception as err:  # truncated zip, bad pickle, missing buffer files: all "corrupt"
        first_line = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ConfigError(f"resume={run_dir!r}: the checkpoint {folder} is unreadable ({first_line})") from None
    if not isinstance(state, dict) or "frames" not in state:
        raise ConfigError(f"resume={run_dir!r}: {folder} is not a cbdpi checkpoint")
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
