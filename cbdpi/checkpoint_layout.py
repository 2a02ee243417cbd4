"""Where a run's checkpoints are and which is the newest, read without loading anything (free of
torch, so that a command line is checked before torch loads): the folder of each generation,
``checkpoints/<frames>[_<copy>]``, and the ``LATEST`` file naming the newest complete one.
``cbdpi.checkpoint`` writes and reads the checkpoints themselves."""

from __future__ import annotations

import os

from cbdpi.errors import ConfigError

CHECKPOINT_DIR = "checkpoints"
LATEST = "LATEST"  # the file naming the newest complete checkpoint (renamed into place)


def generation_key(name: str) -> tuple[int, int] | None:
    """The order of a checkpoint folder's name among a run's generations, ``(frames, copy)``
    (``000000040_1``: a second checkpoint at frame 40), or None where ``name`` is not one."""
    frames, _, copy = name.partition("_")
    if len(frames) != 9 or not frames.isdigit() or not (copy == "" or copy.isdigit()):
        return None
    return int(frames), int(copy or 0)


def latest_checkpoint(run_dir: str) -> str | None:
    """The folder of the newest complete checkpoint of a run, or None."""
    pointer = os.path.join(run_dir, CHECKPOINT_DIR, LATEST)
    if not os.path.isfile(pointer):
        return None
    with open(pointer) as f:
        folder = os.path.join(run_dir, CHECKPOINT_DIR, f.read().strip())
    return folder if os.path.isdir(folder) else None


def checkpoint_frames(run_dir: str) -> int | None:
    """The frame count of a run's newest checkpoint, read from its folder's name (nothing is
    loaded); None where the run has no checkpoint."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        return None
    key = generation_key(os.path.basename(folder))
    return key[0] if key is not None else None


def no_checkpoint_error(run_dir: str) -> ConfigError:
    return ConfigError(f"resume={run_dir!r}: no checkpoint there (expected {CHECKPOINT_DIR}/{LATEST})")
