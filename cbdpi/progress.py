"""A run's progress as log lines, readable without a terminal (a cluster job, ``nohup``, a
launcher's log): Hydra sends the ``logging`` module to ``<run dir>/train.log`` and the console.
The tqdm bar shows the same in a terminal and turns itself off where stderr is not one."""

from __future__ import annotations

import datetime
import logging
import math
import time

log = logging.getLogger("cbdpi")


def _number(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.1f}"


class ProgressLog:
    """Logs one line every ``interval`` frames (frames/total, env steps/s, updates/s, the last
    training and evaluation returns, an ETA), and one line before and after the first update,
    which is where ``torch.compile`` spends its 20-40 s (minutes on a loaded machine).

    ``frames`` is where this process starts (a resumed run's frame); ``seconds_before`` the
    training time of the run before it, as the ``perf/updates_per_s`` scalar counts it."""

    def __init__(self, total_frames: int, frames: int, interval: int, seconds_before: float = 0.0):
        self.total, self.interval, self.seconds_before = total_frames, interval, seconds_before
        self.first_frames = self.last_frames = frames
        self.start = self.last_time = time.perf_counter()
        self._first_update: float | None = None
        self._first_update_done = False

    def first_update_starts(self, frames: int, compiled: bool) -> None:
        if self._first_update is not None:
            return
        self._first_update = time.perf_counter()
        if compiled:
            log.info(
                "first update at frame %d: compiling (torch.compile, 20-40 s, minutes on a loaded machine)", frames
            )
        else:
            log.info("first update at frame %d (not compiled)", frames)

    def first_update_ends(self) -> None:
        if self._first_update is None or self._first_update_done:
            return
        self._first_update_done = True
        log.info("first update done in %.1f s", time.perf_counter() - self._first_update)

    def step(self, frames: int, updates: int, last_return: float, last_eval: float) -> None:
        """After each collected batch: a line where ``interval`` frames have passed since the last."""
        if frames - self.last_frames < self.interval and frames < self.total:
            return
        now = time.perf_counter()
        elapsed = now - self.start
        recent = (frames - self.last_frames) / max(now - self.last_time, 1e-9)  # the rate the ETA assumes
        eta = datetime.timedelta(seconds=round((self.total - frames) / recent)) if recent > 0 else "n/a"
        log.info(
            "frame %d/%d (%.0f%%) | %.2f env steps/s | %.2f updates/s | train return %s | eval return %s | ETA %s",
            frames,
            self.total,
            100 * frames / self.total,
            (frames - self.first_frames) / max(elapsed, 1e-9),
            updates / max(self.seconds_before + elapsed, 1e-9),
            _number(last_return),
            _number(last_eval),
            eta,
        )
        self.last_frames, self.last_time = frames, now
