"""Summarise finished runs: deterministic evaluation return vs frames, mean over runs.

    python benchmarks/summarize_runs.py RUN_DIR [RUN_DIR ...] [--threshold -400]

Reads each run's ``summary.json`` (written by train.py) and prints a markdown table (mean and
min/max over runs at each evaluation frame), frames to reach the threshold per run, wall time,
and one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--threshold", type=float, default=-400.0)
    args = parser.parse_args()
    summaries = {str(run): json.loads((run / "summary.json").read_text()) for run in args.runs}
    curves = {run: dict(map(tuple, s["eval_returns"])) for run, s in summaries.items()}
    frames = sorted(set.intersection(*(set(c) for c in curves.values())))
    print("| frames | mean eval return | min | max |\n|---|---|---|---|")
    table = []
    for f in frames:
        values = [c[f] for c in curves.values()]
        mean = sum(values) / len(values)
        table.append([f, mean])
        print(f"| {f} | {mean:.0f} | {min(values):.0f} | {max(values):.0f} |")
    reach = {run: next((f for f, v in sorted(c.items()) if v >= args.threshold), None) for run, c in curves.items()}
    hours = {run: s["seconds"] / 3600 for run, s in summaries.items()}
    for run in summaries:
        print(f"{run}: first eval >= {args.threshold:g} at {reach[run]} frames, {hours[run] * 60:.1f} min")
    print(
        json.dumps(
            {
                "mean_curve": table,
                "frames_to_threshold": reach,
                "minutes": {r: round(h * 60, 1) for r, h in hours.items()},
            }
        )
    )


if __name__ == "__main__":
    main()
