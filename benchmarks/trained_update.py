"""Time a run's update at the state it has trained to, with denormal floats flushed and kept.

Loads the newest checkpoint of a run directory (its configuration, networks, optimisers and
replay buffer), samples a few batches and times Algorithm 1's update on them, alternately in a
child process that flushes denormals (``cbdpi.machine.tune_cpu``, the default of every entry point)
and in one that keeps them, so that both start from the same trained state: denormals arise as
training goes on, and a freshly initialised agent (``update_step.py``) has none. One child per
mode and round, because OpenMP's worker threads take the flag when they are created. Prints one
JSON line: the median ms per update of each mode, their ratio, and the share of denormal values
in the checkpoint's networks and optimiser states.

    python benchmarks/trained_update.py ~/cbdpi-runs/BipedalWalker-v3/cbdpi_critics_16/0 [--threads 1 --rounds 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import torch


def denormal_counts(state) -> tuple[int, int]:
    """(floating-point elements, denormal ones) in a nested state dict."""
    if isinstance(state, dict):
        counts = [denormal_counts(value) for value in state.values()]
        return sum(c[0] for c in counts), sum(c[1] for c in counts)
    if isinstance(state, list | tuple):
        counts = [denormal_counts(value) for value in state]
        return sum(c[0] for c in counts), sum(c[1] for c in counts)
    if torch.is_tensor(state) and state.is_floating_point():
        tiny = torch.finfo(state.dtype).tiny
        return state.numel(), int(((state != 0) & (state.abs() < tiny)).sum())
    return 0, 0


def time_updates(run_dir: str, flush: bool, threads: int, updates: int) -> dict:
    from cbdpi.agent import restore_agent
    from cbdpi.machine import tune_cpu, tune_malloc

    tune_cpu() if flush else tune_malloc()  # before torch's first multi-threaded operation
    torch.set_num_threads(threads)
    agent, saved = restore_agent(run_dir, compile=None, with_buffer=True)
    updater, replay_buffer = agent.updater, agent.replay_buffer
    torch.manual_seed(0)  # the same batches in every child
    batches = [updater.sample(replay_buffer) for _ in range(updates + 1)]
    updater.update(batches[0])  # compiles
    times = []
    for batch in batches[1:]:
        start = time.perf_counter()
        updater.update(batch)
        times.append(time.perf_counter() - start)
    elements, denormals = denormal_counts({"loss": saved["loss"], "updater": saved["updater"]})
    return {
        "ms": 1000 * statistics.median(times),
        "frames": saved["frames"],
        "elements": elements,
        "denormals": denormals,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--child", choices=["flush", "keep"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(time_updates(args.run_dir, args.child == "flush", args.threads, args.updates)))
        return
    results = {"flush": [], "keep": []}
    for _ in range(args.rounds):
        for mode in ("keep", "flush"):
            command = [sys.executable, __file__, args.run_dir, "--child", mode, "--threads", str(args.threads)]
            child = subprocess.run([*command, "--updates", str(args.updates)], capture_output=True, text=True)
            if child.returncode != 0:
                sys.exit(f"trained_update: the {mode} child failed: {child.stderr.strip().splitlines()[-1]}")
            results[mode].append(json.loads(child.stdout.strip().splitlines()[-1]))
    keep = statistics.median(r["ms"] for r in results["keep"])
    flush = statistics.median(r["ms"] for r in results["flush"])
    first = results["keep"][0]
    line = {
        "run_dir": args.run_dir,
        "frames": first["frames"],
        "threads": args.threads,
        "keep_denormals_ms": round(keep, 1),
        "flush_denormals_ms": round(flush, 1),
        "keep_over_flush": round(keep / flush, 3),
        "per_round_ms": {mode: [round(r["ms"], 1) for r in rs] for mode, rs in results.items()},
        "state_elements": first["elements"],
        "state_denormals": first["denormals"],
    }
    print(json.dumps(line))


if __name__ == "__main__":
    main()
