"""Steady-state cost of one env step of a whole training run, through ``train.py``'s loop and
through the README's Python snippet (``make_cbdpi`` + a ``Collector``); prints one JSON line.

Each variant runs in a fresh process for ``--frames`` frames (Pendulum-v1's configuration by
default, no evaluation); the time of every collector batch is recorded and the median over the
second half of the run is reported (the first updates compile), with the process's wall time:

  train_step_ms / snippet_step_ms     median ms per env step (collect + store + update + logging)
  train_wall_s / snippet_wall_s       the whole process, compilation included
  snippet_over_train                  snippet_step_ms / train_step_ms

    python benchmarks/train_loop.py                       # ~6 minutes on 2 cores
    python benchmarks/train_loop.py --overrides precision=bf16
    python benchmarks/train_loop.py --root <other checkout> --only train   # the same run of another commit
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Runs inside the child: records the time of each batch the collector yields.
TIMING = """
import sys, time, json, atexit
sys.path.insert(0, {root!r})
import torchrl.collectors
TIMES = []
_iter = torchrl.collectors.Collector.__iter__
def _timed_iter(self):
    for data in _iter(self):
        TIMES.append(time.perf_counter())
        yield data
torchrl.collectors.Collector.__iter__ = _timed_iter
atexit.register(lambda: print("BATCH_TIMES " + json.dumps(TIMES), file=sys.stderr))
"""

TRAIN = """
sys.argv = ["train.py", *{overrides!r}, "hydra.run.dir={run_dir}"]
import runpy
runpy.run_path({root!r} + "/train.py", run_name="__main__")
"""


def readme_python_code() -> str:
    """The Python block of the README's "Using the parts without train.py" section."""
    section = (ROOT / "README.md").read_text().split("## Using the parts without train.py", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def readme_snippet(frames: int, overrides: list[str]) -> str:
    code = readme_python_code().replace('["env=Pendulum-v1"]', repr(["env=Pendulum-v1", *overrides]))
    return code.replace("total_frames=15_000", f"total_frames={frames}")


def run_variant(code: str) -> dict:
    start = time.perf_counter()
    env = dict(os.environ, WANDB_SILENT="true")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(result.stderr[-3000:])
    times = json.loads(result.stderr.split("BATCH_TIMES ", 1)[1].splitlines()[0])
    steps = [b - a for a, b in zip(times, times[1:])]
    return {"step_ms": round(1000 * statistics.median(steps[len(steps) // 2 :]), 1), "wall_s": round(wall, 1)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--overrides", nargs="*", default=[], help="train.py overrides, after env=Pendulum-v1")
    parser.add_argument("--root", default=str(ROOT), help="the checkout whose train.py runs")
    parser.add_argument("--only", choices=["train", "snippet"])
    args = parser.parse_args()
    overrides = [*args.overrides]
    result = {"frames": args.frames, "overrides": overrides, "root": args.root}
    if args.only != "snippet":
        with tempfile.TemporaryDirectory() as tmp:
            train_overrides = [
                "env=Pendulum-v1",
                f"collector.total_frames={args.frames}",
                "eval.interval=0",
                *overrides,
            ]
            code = TIMING.format(root=args.root) + TRAIN.format(overrides=train_overrides, run_dir=tmp, root=args.root)
            timing = run_variant(code)
        result.update(train_step_ms=timing["step_ms"], train_wall_s=timing["wall_s"])
    if args.only != "train":
        timing = run_variant(TIMING.format(root=args.root) + readme_snippet(args.frames, overrides))
        result.update(snippet_step_ms=timing["step_ms"], snippet_wall_s=timing["wall_s"])
    if "train_step_ms" in result and "snippet_step_ms" in result:
        result["snippet_over_train"] = round(result["snippet_step_ms"] / result["train_step_ms"], 2)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
