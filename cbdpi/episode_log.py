"""One row per ended training episode, as the run saw it: ``<run dir>/<logger.exp_name>/episodes.csv``
with the env step it ended at, its return, its length, whether the env terminated it, and how it
ended (``cbdpi.endings``). Beside the CSV logger's scalars, and like them rewound to the checkpoint a
continued run starts from (``cbdpi.log_files``); written whatever ``logger.backend`` is, since the
analysis reads it."""

from __future__ import annotations

import csv
import os

from tensordict import TensorDictBase

from cbdpi.endings import ending
from cbdpi.hooks import Hook
from cbdpi.log_files import rewind_csv

EPISODES_FILE = "episodes.csv"
COLUMNS = ("step", "return", "length", "terminated", "ending")


def ended_episodes(data: TensorDictBase, frames_before: int, env: str) -> list[dict]:
    """The episodes a collector batch ended, in the order they ended, one dict per episode with
    ``COLUMNS``. ``data`` is the batch as collected (time its last dimension, every env of the
    batch stepping together) and ``frames_before`` the env steps collected before it, so an
    episode ending at time index t ended at env step ``frames_before + (t + 1) * envs``."""
    done = data["next", "done"].squeeze(-1)
    if not done.any():
        return []
    envs = done.numel() // done.shape[-1]
    time = done.nonzero()[:, -1]
    nxt = data["next"]
    columns = {
        "step": (frames_before + (time + 1) * envs).tolist(),
        "return": nxt["episode_reward"].squeeze(-1)[done].tolist(),
        "length": nxt["step_count"].squeeze(-1)[done].tolist(),
        "terminated": nxt["terminated"].squeeze(-1)[done].tolist(),
        "reward": nxt["reward"].squeeze(-1)[done].tolist(),
    }
    rows = [
        {
            "step": int(step),
            "return": float(ret),
            "length": int(length),
            "terminated": int(bool(term)),
            "ending": ending(env, bool(term), reward),
        }
        for step, ret, length, term, reward in zip(*columns.values())
    ]
    return sorted(rows, key=lambda row: row["step"])


def episode_scalars(episodes: list[dict]) -> dict:
    """The ``train/*`` scalars of a batch's ended episodes (their means and number) for the
    logger: what TensorBoard and wandb show; the per-episode record is the CSV."""
    if not episodes:
        return {}
    count = len(episodes)
    return {
        "train/episode_return": sum(e["return"] for e in episodes) / count,
        "train/episode_terminated": sum(e["terminated"] for e in episodes) / count,
        "train/episode_length": sum(e["length"] for e in episodes) / count,
        "train/episodes_ended": count,
    }


class EpisodeLog(Hook):
    """Appends the rows of the episodes each batch ended (``run.ended_episodes``) to ``path``."""

    def __init__(self, path: str):
        self.path = path

    def on_start(self, run) -> None:
        if run.resumed_from is not None:
            rewind_csv(self.path, run.resumed_from)

    def after_batch(self, run, metrics: dict) -> None:
        if not run.ended_episodes:
            return
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        new = not os.path.isfile(self.path) or os.path.getsize(self.path) == 0
        with open(self.path, "a", newline="") as f:
            writer = csv.DictWriter(f, COLUMNS, lineterminator="\n")
            if new:
                writer.writeheader()
            writer.writerows(run.ended_episodes)
