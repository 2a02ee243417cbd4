"""Checkpoints that a crash cannot corrupt, and what a run needs to resume exactly.

Layout under the run directory::

    checkpoints/
        LATEST                  # the name of the newest complete checkpoint (renamed into place)
        000040000/...           # the generation before it (``checkpoint.keep`` are kept)
        000050000/state.pt      # networks, optimisers, counters, RNG states, env state, summary,
                                # and the replay buffer's state without its rows (writer cursor,
                                # sampler, number of rows, capacity)
        000050000/replay_rows/  # the buffer's filled rows [0, len), a memory-mapped TensorDict
        000050000/SHA256SUMS    # the sha256 of every other file (``sha256sum -c`` reads it too)

A checkpoint is written into a fresh folder, then ``LATEST`` is switched to it with an atomic
rename, then all but the newest ``keep`` folders are deleted: a process killed at any moment
leaves ``LATEST`` naming a complete checkpoint. A write that fails (a full disk, a file-size
limit) leaves the folders as they were and raises ``CheckpointWriteError``.

Loading checks every file against ``SHA256SUMS``; where the newest checkpoint is unreadable or
fails its digest, the one before it is used, with one warning line. ``state.pt`` is read with
``torch.load(weights_only=True)``: tensors, numbers, strings, containers and numpy's RNG state
only, so a crafted file cannot run code when loaded (``ConfigError`` naming what it would call).

Only the filled rows of the buffer are written, so a checkpoint grows with the data collected, not
with ``replay_buffer.capacity`` (TorchRL's ``ReplayBuffer.dumps`` writes the whole preallocated
storage: 77 MB for 5k Pendulum frames in a 1M buffer). A buffer that has wrapped around is full:
all its rows are written, and the writer's cursor says where the next one goes.

The names of this layout, the reading of ``LATEST`` and the run's lock live in ``cbdpi.run_dir``,
which needs no torch.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import pickle
import random
import re
import shutil
import sys
from typing import NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict

from cbdpi.errors import CheckpointWriteError, ConfigError, first_line
from cbdpi.run_dir import CHECKPOINT_DIR, LATEST, generation_key, latest_checkpoint, no_checkpoint_error

STATE_FILE = "state.pt"
BUFFER_ROWS_DIR = "replay_rows"
BUFFER_STATE = "replay_buffer"  # its key in state.pt
DIGEST_FILE = "SHA256SUMS"

# What state.pt may hold beyond what torch's weights_only unpickler allows by itself: numpy arrays
# (numpy's RNG state, a dm_control task's RandomState). An array is rebuilt from its dtype and
# bytes; none of these calls anything else.
_numpy_core = getattr(np, "_core", None) or np.core
_DTYPES = [t for t in vars(np.dtypes).values() if isinstance(t, type) and issubclass(t, np.dtype)]
SAFE_GLOBALS = [_numpy_core.multiarray._reconstruct, np.ndarray, np.dtype, *_DTYPES]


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


def save_checkpoint(run_dir: str, state: dict, replay_buffer=None, keep: int = 1) -> str:
    """Write ``state`` (anything ``torch.save`` takes) and the replay buffer as the newest
    checkpoint, keeping the ``keep`` newest; returns its folder. A ``CheckpointWriteError`` where
    the disk refuses the write: the checkpoints already there are left as they were."""
    root = os.path.join(run_dir, CHECKPOINT_DIR)
    os.makedirs(root, exist_ok=True)
    frames = state["frames"]
    name, copy = f"{frames:09d}", 1
    while os.path.exists(os.path.join(root, name)):  # never overwrite the folder LATEST may name
        name, copy = f"{frames:09d}_{copy}", copy + 1
    folder = os.path.join(root, name)
    staging = folder + ".partial"
    shutil.rmtree(staging, ignore_errors=True)
    rows = _filled_rows(replay_buffer) if replay_buffer is not None else None
    if replay_buffer is not None:
        state = {**state, BUFFER_STATE: buffer_state(replay_buffer)}
    payload = io.BytesIO()  # serialised first: the file write below then reports the disk's errno
    torch.save(state, payload)
    try:
        _check_free_space(root, payload.getbuffer().nbytes + (rows.bytes() if rows is not None else 0))
        os.makedirs(staging)
        if rows is not None:
            rows.memmap(os.path.join(staging, BUFFER_ROWS_DIR), copy_existing=True)
        with open(os.path.join(staging, STATE_FILE), "wb") as f:
            f.write(payload.getbuffer())
        _write_digests(staging)
        _fsync_tree(staging)
        os.replace(staging, folder)
        pointer = os.path.join(root, LATEST)
        with open(pointer + ".tmp", "w") as f:
            f.write(name + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(pointer + ".tmp", pointer)
    except (OSError, RuntimeError) as err:  # torch and tensordict report a refused file write as RuntimeError
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(folder, ignore_errors=True)  # moved into place, though LATEST could not be switched to it
        with contextlib.suppress(OSError):
            os.remove(os.path.join(root, LATEST) + ".tmp")
        previous = latest_checkpoint(run_dir)
        kept = f"the previous one, {previous}, is kept" if previous else "there is no earlier checkpoint"
        raise CheckpointWriteError(
            f"could not write the checkpoint at frame {frames} in {root} ({_write_error(err)}); {kept}"
        ) from None
    _prune(root, name, keep)
    return folder


def _filled_rows(replay_buffer):
    """The filled rows of the buffer's storage, on the host; None when it is empty."""
    storage = replay_buffer.storage
    rows = len(storage)
    if not rows:
        return None
    # a slice of the storage: only these rows are copied, straight from RAM or from the live
    # memory-mapped files to the checkpoint's files (from a GPU buffer, through the host)
    filled = storage._storage[:rows]
    return filled if filled.device is None or filled.device.type == "cpu" else filled.to("cpu")


def _check_free_space(root: str, need: int) -> None:
    # the rows are written through memory maps: on a full disk a page written there kills the
    # process (SIGBUS) rather than failing a write call, so a write that cannot fit is not begun
    free = shutil.disk_usage(root).free
    if need > free:
        raise OSError(
            errno.ENOSPC,
            f"{os.strerror(errno.ENOSPC)}: it needs {need / 2**20:.1f} MiB, {free / 2**20:.1f} MiB are free",
        )


def _write_error(err: BaseException) -> str:
    if isinstance(err, OSError) and err.errno is not None:
        name = errno.errorcode.get(err.errno, str(err.errno))
        return f"{name}: {err.strerror}" if err.strerror else name
    return first_line(err)


def _prune(root: str, newest: str, keep: int) -> None:
    """Keep the ``keep`` newest checkpoints up to ``newest``. Folders of more frames than
    ``newest`` are of a future that was abandoned (a resume that fell back to an older
    checkpoint), and leftovers of interrupted writes go too."""
    newest_key = generation_key(newest)
    generations = sorted(
        (entry for entry in os.listdir(root) if (key := generation_key(entry)) and key <= newest_key),
        key=generation_key,
    )
    kept = set(generations[-keep:]) | {newest, LATEST}
    for entry in os.listdir(root):
        if entry not in kept:
            path = os.path.join(root, entry)
            shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)


def _sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files(folder: str) -> list[str]:
    return sorted(
        os.path.relpath(os.path.join(dirpath, file), folder) for dirpath, _, files in os.walk(folder) for file in files
    )


def _write_digests(folder: str) -> None:
    lines = [f"{_sha256(os.path.join(folder, path))}  {path}\n" for path in _files(folder) if path != DIGEST_FILE]
    with open(os.path.join(folder, DIGEST_FILE), "w") as f:
        f.writelines(lines)


def verify_digests(folder: str) -> None:
    """Check every file of a checkpoint against its ``SHA256SUMS``; ``UnusableCheckpoint`` naming
    the first that is missing or differs. A checkpoint written before digests were has none:
    nothing to check."""
    path = os.path.join(folder, DIGEST_FILE)
    if not os.path.isfile(path):
        return
    with open(path) as f:
        for line in f:
            expected, _, name = line.rstrip("\n").partition("  ")
            file = os.path.join(folder, name)
            if not os.path.isfile(file):
                raise UnusableCheckpoint(f"{file} is missing")
            if _sha256(file) != expected:
                raise UnusableCheckpoint(f"{file} fails its sha256 digest")


def buffer_state(replay_buffer) -> dict:
    """What state.pt keeps of the buffer besides its rows: TorchRL's ``state_dict`` of the buffer
    without the storage, the number of rows and the capacity."""
    storage = replay_buffer.storage
    state = {key: value for key, value in replay_buffer.state_dict().items() if key != "_storage"}
    return {**state, "rows": len(storage), "capacity": storage.max_size}


def load_buffer_rows(replay_buffer, folder: str, state: dict) -> None:
    """Put the rows written by ``save_checkpoint`` back into a freshly built, empty
    ``replay_buffer`` of the same capacity, with its writer cursor, sampler and other state."""
    storage = replay_buffer.storage
    if state["capacity"] != storage.max_size:
        raise OtherCapacity(f"the checkpoint's buffer holds {state['capacity']} rows, this one {storage.max_size}")
    rows = state["rows"]
    if rows:
        saved = TensorDict.load_memmap(folder, allow_pickle=False)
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


class OtherCapacity(ValueError):
    """A checkpoint's buffer of another capacity than the run's."""


class UnusableCheckpoint(Exception):
    """A checkpoint folder that cannot be loaded as written: a file missing, differing from its
    digest, or unreadable."""


def load_checkpoint(run_dir: str, replay_buffer=None, setting: str | None = None, resuming: bool = False) -> dict:
    """The state of a run's newest usable checkpoint (and its replay buffer loaded into
    ``replay_buffer``). Where the newest is unusable, the newest of the generations before it
    that is, with one warning line naming the file at fault and the frames the older one lacks
    (``resuming``: which the run trains again; the unusable ones are then set aside, see
    ``set_aside``). A ``ConfigError`` naming ``setting`` (default ``resume=<run_dir>``) where none
    is usable or one would run code, and ``resume`` where there is none."""
    folder, state, unusable = _load_usable(run_dir, replay_buffer, setting or f"resume={run_dir!r}", resuming)
    if resuming:
        set_aside(folder, unusable)
    return state


def set_aside(folder: str, unusable: list[str]) -> None:
    """A resumed run continues from ``folder``: ``LATEST`` names it and the ``unusable`` newer
    checkpoints become ``<name>.unusable``, no longer generations (the next checkpoint removes
    them), so that they neither take the place of a usable generation nor are tried again."""
    if not unusable:
        return
    for path in unusable:
        os.replace(path, path + ".unusable")
    pointer = os.path.join(os.path.dirname(folder), LATEST)
    with open(pointer + ".tmp", "w") as f:
        f.write(os.path.basename(folder) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(pointer + ".tmp", pointer)


def _load_usable(run_dir: str, replay_buffer, setting: str, resuming: bool) -> tuple[str, dict, list[str]]:
    folders = checkpoint_generations(run_dir)
    if not folders:
        raise no_checkpoint_error(run_dir)
    failures = []
    for folder in folders:
        try:
            state = _load_folder(folder, replay_buffer, setting)
        except UnusableCheckpoint as err:
            failures.append(f"{folder} is unusable ({err})" if failures else str(err))
            if replay_buffer is not None:
                replay_buffer.empty()
            continue
        if failures:
            newest, frames = generation_key(os.path.basename(folders[0]))[0], state["frames"]
            lost = "will be trained again" if resuming else "are not in it"
            print(
                f"cbdpi: warning: the checkpoint {folders[0]} is unusable ({'; '.join(failures)}); using the one "
                f"before it, {folder} (frame {frames}): frames {frames + 1}-{newest} {lost}",
                file=sys.stderr,
            )
        return folder, state, folders[: folders.index(folder)]
    older = f"; so is every one before it ({'; '.join(failures[1:])})" if len(failures) > 1 else ""
    raise ConfigError(f"{setting}: the checkpoint {folders[0]} is unreadable ({failures[0]}){older}")


def checkpoint_generations(run_dir: str) -> list[str]:
    """The folders of a run's checkpoints, newest first: the one ``LATEST`` names, then the
    generations kept before it (none where ``LATEST`` names nothing)."""
    newest = latest_checkpoint(run_dir)
    if newest is None:
        return []
    root, newest_key = os.path.dirname(newest), generation_key(os.path.basename(newest))
    older = [
        entry
        for entry in os.listdir(root)
        if (key := generation_key(entry)) and key < newest_key and os.path.isdir(os.path.join(root, entry))
    ]
    return [newest, *(os.path.join(root, entry) for entry in sorted(older, key=generation_key, reverse=True))]


def read_state(path: str) -> dict:
    """A ``state.pt`` as written (the replay buffer's state included), on the CPU; an
    ``UnpicklingError`` where its pickle would call anything but what ``SAFE_GLOBALS`` allows."""
    with torch.serialization.safe_globals(SAFE_GLOBALS):
        return torch.load(path, map_location="cpu", weights_only=True)


def _load_folder(folder: str, replay_buffer, setting: str) -> dict:
    verify_digests(folder)
    path = os.path.join(folder, STATE_FILE)
    try:
        state = read_state(path)
    except pickle.UnpicklingError as err:
        calls = re.findall(r"GLOBAL (\S+)", str(err))
        if calls:  # a file that loads only by calling something: refused, not a fallback
            raise ConfigError(
                f"{setting}: {path} would call {calls[0]} when loaded; refused "
                "(a cbdpi checkpoint holds tensors, numbers and RNG states only)"
            ) from None
        raise UnusableCheckpoint(f"{path} is unreadable: {first_line(err)}") from None
    except Exception as err:  # a truncated zip, a bad pickle: corrupt
        raise UnusableCheckpoint(f"{path} is unreadable: {first_line(err)}") from None
    if not isinstance(state, dict) or "frames" not in state:
        raise UnusableCheckpoint(f"{path} is not a cbdpi checkpoint")
    buffer = state.pop(BUFFER_STATE, None)
    if replay_buffer is not None and buffer is not None:
        try:
            load_buffer_rows(replay_buffer, os.path.join(folder, BUFFER_ROWS_DIR), buffer)
        except OtherCapacity as err:
            raise another_configuration(setting, folder, err) from None
        except Exception as err:  # missing or truncated row files
            raise UnusableCheckpoint(f"{os.path.join(folder, BUFFER_ROWS_DIR)}: {first_line(err)}") from None
    return state


def restore_learning(
    run_dir: str, loss, updater, replay_buffer=None, setting: str | None = None, resuming: bool = False
) -> dict:
    """Load the newest usable checkpoint of ``run_dir`` into ``loss`` and ``updater`` (and its rows
    into ``replay_buffer``); the saved state (frames, counters, env, RNG). The one way any part of
    cbdpi restores an agent: a resumed run, a replayed evaluation, a benchmark of a trained state.
    A ``ConfigError`` where the checkpoint is of another algorithm or env than ``loss``
    (``resuming``: as ``load_checkpoint``'s, once the state fits)."""
    setting = setting or f"resume={run_dir!r}"
    folder, state, unusable = _load_usable(run_dir, replay_buffer, setting, resuming)
    try:
        loss.load_state_dict(state["loss"])
        updater.load_state_dict(state["updater"])
    except (KeyError, RuntimeError, ValueError) as err:  # missing or unexpected keys, other shapes
        raise another_configuration(setting, folder, err) from None
    if resuming:
        set_aside(folder, unusable)
    return state


def another_configuration(setting: str, folder: str, err: BaseException) -> ConfigError:
    return ConfigError(
        f"{setting}: the checkpoint {folder} is of another configuration than the run's config.yaml "
        f"(another algorithm or env?): {first_line(err)}"
    )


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
    from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater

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
        actor, loss = make_actor_and_loss(cfg, env)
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
