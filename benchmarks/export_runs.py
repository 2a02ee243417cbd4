"""Copy the small results of every run under a folder (CSV logs, configs, summaries, train.log)
to another, laid out the same, so that ``cbdpi.analysis`` reads them there:
what a repository keeps of long runs. No checkpoint, replay buffer, lock or wandb file.

    python benchmarks/export_runs.py multirun/peers_bipedal docs/runs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cbdpi.export import export_results  # noqa: E402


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
