"""The small results of runs copied out of a folder of run directories, laid out the same (CSV
logs, configs, summaries, train.log, a study's trial.json): what a repository keeps of long runs,
so that a lost machine loses only checkpoints. No checkpoint, replay buffer, lock, wandb file or
study database (a study is kept as ``cbdpi.study --export``'s study.json)."""

from __future__ import annotations

import shutil
from pathlib import Path

from cbdpi.checkpoint_layout import CHECKPOINT_DIR
from cbdpi.run_lock import LOCK_FILE

RESULT_SUFFIXES = (".csv", ".json", ".yaml", ".log")
NOT_RESULTS = (CHECKPOINT_DIR, "replay_buffer", "wandb", LOCK_FILE, "optuna.db")


def export_results(runs: Path, dest: Path) -> int:
    """Copy the small results under ``runs`` to ``dest``; the number of files copied."""
    copied = 0
    for path in sorted(Path(runs).rglob("*")):
        relative = path.relative_to(runs)
        if not path.is_file() or path.suffix not in RESULT_SUFFIXES or any(p in NOT_RESULTS for p in relative.parts):
            continue
        target = Path(dest) / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
        copied += 1
    return copied
