"""A run's counters (what every checkpoint saves of its progress), its training clock, and the one
rule of when learning begins, which ``train.py``'s runs and the Python API share."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass


@dataclass
class RunCounters:
    """How far the run has got: what the run itself counts (its hooks count the rest)."""

    frames: int = 0  # env steps collected
    last_return: float = math.nan  # of the last finished training episode
    seconds: float = 0.0  # training time, over every process of the run, when the state was taken

    def state_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_state_dict(cls, state: dict) -> RunCounters:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in state.items() if key in known})


class TrainingClock:
    """The training time of this process (``elapsed``) and of the whole run (``seconds``: the
    processes before it included), from ``restart`` on."""

    def __init__(self, frames: int, seconds_before: float):
        self.seconds_before = seconds_before
        self.restart(frames)

    def restart(self, frames: int) -> None:
        self.start, self.first_frames = time.perf_counter(), frames

    def elapsed(self) -> float:
        return max(time.perf_counter() - self.start, 1e-9)

    def seconds(self) -> float:
        return self.seconds_before + self.elapsed()

    def env_steps_per_s(self, frames: int) -> float:
        """Env steps per second of this process."""
        return (frames - self.first_frames) / self.elapsed()

    def updates_per_s(self, updates: int) -> float:
        """Updates per second of the run's training time (``perf/updates_per_s``)."""
        return updates / self.seconds()


def learning_begun(frames: int, stored: int, init_random_frames: int, batch_size: int) -> bool:
    """Whether updates run: the ``collector.init_random_frames`` warm-up is over (``frames``
    collected) and the buffer holds a batch (``stored`` transitions)."""
    return frames >= init_random_frames and stored >= batch_size
