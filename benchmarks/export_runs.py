"""Copy the small results of every run under a folder (CSV logs, configs, summaries, train.log)
to another, laid out the same, so that ``cbdpi.analysis`` reads them there:
what a repository keeps of long runs. No checkpoint, replay buffer, lock or wandb file.

    python benchmarks/export_runs.py multirun/peers_bipedal docs/runs
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbdpi.run_dir import CHECKPOINT_DIR, LOCK_FILE  # noqa: E402

RESULT_SUFFIXES = (".csv", ".json", ".yaml", ".log")
NOT_RESULTS = (CHECKPOINT_DIR, "replay_buffer", "wandb", LOCK_FILE, "optuna.db")


def export_results(runs: Path, dest: Path) -> int:
    """Copy the small results under ``runs`` to ``dest``; the number of files copied."""
    copied = 0
    for path in sorted(runs.rglob("*")):
        relative = path.relative_to(runs)
        if not path.is_file() or path.suffix not in RESULT_SUFFIXES or any(p in NOT_RESULTS for p in relative.parts):
            continue
        target = dest / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
        copied += 1
    return copied


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, help="a folder of run directories (a sweep directory)")
    parser.add_argument("dest", type=Path)
    args = parser.parse_args(argv)
    if not args.runs.is_dir():
        parser.error(f"{args.runs}: no such directory")
    copied = export_results(args.runs.resolve(), args.dest.resolve())
    print(f"export_runs: {copied} files copied from {args.runs} to {args.dest}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
