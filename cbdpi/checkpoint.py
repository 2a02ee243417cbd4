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
all its rows are written, and the writer's cursor says where the next one goes.

The names of this layout, the reading of ``LATEST`` and the run's lock live in ``cbdpi.run_dir``,
which needs no torch.
"""

from __future__ import annotations

import os
import random
import shutil
from typing import NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict

from cbdpi.errors import ConfigError, first_line
from cbdpi.run_dir import CHECKPOINT_DIR, LATEST, latest_checkpoint, no_checkpoint_error

STATE_FILE = "state.pt"
BUFFER_ROWS_DIR = "replay_rows"
BUFFER_STATE = "replay_buffer"  # its key in state.pt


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
        # memory-mapped files to the checkpoint's files (from a GPU buffer, through the host)
        filled = storage._storage[:rows]
        filled = filled if filled.device is None or filled.device.type == "cpu" else filled.to("cpu")
        filled.memmap(folder, copy_existing=True)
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
    except Exception as err:  # truncated zip, bad pickle, missing buffer files: all "corrupt"
        raise ConfigError(f"{setting}: the checkpoint {folder} is unreadable ({first_line(err)})") from None
    if not isinstance(state, dict) or "frames" not in state:
        raise ConfigError(f"{setting}: {folder} is not a cbdpi checkpoint")
    return state


def restore_learning(run_dir: str, loss, updater, replay_buffer=None, setting: str | None = None) -> dict:
    """Load the newest checkpoint of ``run_dir`` into ``loss`` and ``updater`` (and its rows into
    ``replay_buffer``); the saved state (frames, counters, env, RNG). The one way any part of
    cbdpi restores an agent: a resumed run, a replayed evaluation, a benchmark of a trained state."""
    state = load_checkpoint(run_dir, replay_buffer, setting)
    loss.load_state_dict(state["loss"])
    updater.load_state_dict(state["updater"])
    return state


class RestoredAgent(NamedTuple):
    cfg: DictConfig  # the run's config.yaml (with compile as asked)
    actor: torch.nn.Module
    loss: torch.nn.Module
    updater: object
    replay_buffer: object | None  # the buffer's rows, where asked for
    state: dict  # the checkpoint (frames, counters, ...)


def load_run_agent(run_dir: str, *, compile: bool | None = False, with_buffer: bool = False) -> RestoredAgent:
    """The agent of ``run_dir``'s newest checkpoint, rebuilt on the CPU from the run's own
    ``config.yaml`` (``compile``: whether its updates are compiled, None: as the run was;
    ``with_buffer``: its replay buffer too). A ``ConfigError`` naming the directory where it is not a run, holds no
    checkpoint, or holds one of another configuration."""
    from cbdpi.builders import make_agent, make_env, make_replay_buffer, make_updater

    config = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(config):
        raise ConfigError(f"{run_dir!r}: no config.yaml there: not a run directory")
    folder = latest_checkpoint(run_dir)
    if folder is None:
        raise ConfigError(f"{run_dir!r}: no checkpoint (checkpoints/LATEST is missing)")
    cfg = OmegaConf.load(config)
    missing = [key for key in ("seed", "env", "eval.episodes") if OmegaConf.select(cfg, key) is None]
    if missing:
        raise ConfigError(f"{run_dir!r}: its config.yaml has no {', '.join(missing)}: not a cbdpi run's configuration")
    if compile is not None:
        cfg = OmegaConf.merge(cfg, {"compile": compile})
    env = make_env(cfg.env, cfg.seed, num_envs=1)  # for the specs
    try:
        actor, loss = make_agent(cfg, env)
        updater = make_updater(cfg, loss)
        replay_buffer = make_replay_buffer(cfg, None, env) if with_buffer else None
        state = restore_learning(run_dir, loss, updater, replay_buffer, setting=repr(run_dir))
    except ConfigError:
        raise
    except Exception as err:  # a checkpoint of another configuration
        raise ConfigError(f"{run_dir!r}: cannot load {folder} ({first_line(err)})") from None
    finally:
        env.close()
    return RestoredAgent(cfg, actor, loss, updater, replay_buffer, state)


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
