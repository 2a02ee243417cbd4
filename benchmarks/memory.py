"""Memory of acting and of training on BipedalWalker shapes; prints one JSON line.

  act_*     one actor call on ``--observations`` (5000) observations at once: 24-d observations,
            4-d actions, 256 hidden units, 4096 candidates; RSS before it, the peak during it and
            what stays resident after it
  probe_*   ``--calls`` (200) actor calls of ``--call-observations`` (100) each: RSS before the
            first, after the first and after the last (flat: nothing accumulates between calls)
  train_*   a BipedalWalker ``train.py`` run of ``--train-frames`` frames: its RSS every 1000
            frames (``train_rss_mb``, frame -> MB) and its peak

Each part runs in a fresh process that first calls ``tune_malloc()``, as ``train.py`` does, so
every peak is that part's own. The actor's output layer is random with a low bias, so a quarter
of the observations accept no candidate and the fallback (``actor.on_reject``) runs as well.

The paper's configuration takes ~0.4 s per env step on 2 cores, so the run uses a reduced one by
default (``--train-overrides``, default ``critics=2 replay_buffer.batch_size=64``); pass
``--train-overrides ''`` for the paper's, and ``--train-frames 0`` to skip the run.

    python benchmarks/memory.py                        # ~3-5 minutes on 2 cores
    python benchmarks/memory.py --train-frames 20000   # the RSS curve over 20k frames
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REDUCED = "critics=2 replay_buffer.batch_size=64"


def rss_mb(pid: int | str = "self") -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


def peak_rss_mb(*seen: float | None) -> float:
    """The process's peak RSS: getrusage's, or the current or an earlier RSS reading (``seen``)
    where that is higher. The kernel's peak can trail an RSS read a moment earlier (measured: 529.6
    against 529.8 MB); a peak is never below an RSS the process had."""
    readings = [rss_mb(), *seen]
    return max([round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)] + [r for r in readings if r])


def make_actor():
    import torch
    from torchrl.data import Bounded

    from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork

    torch.manual_seed(0)
    network = DiscriminatorNetwork(24, 4, [256], zero_init_output=False)
    with torch.no_grad():
        network.net.output_layer[1].fill_(-8.0)  # pi ~ 3e-4: ~1 candidate in 4096 accepted
    spec = Bounded(low=-torch.ones(4), high=torch.ones(4), shape=(4,))
    return DiscriminatorActor(network, spec, num_candidates=4096)


def observations(count: int):
    import torch
    from tensordict import TensorDict

    return TensorDict({"observation": torch.randn(count, 24)}, [count])


def part_act(args) -> dict:
    actor = make_actor()
    actor(observations(1))
    before = rss_mb()
    start = time.perf_counter()
    actions = actor(observations(args.observations))["action"]
    seconds = time.perf_counter() - start
    assert actions.shape == (args.observations, 4)
    del actions
    return {
        "act_observations": args.observations,
        "act_rss_before_mb": before,
        "act_peak_rss_mb": peak_rss_mb(before),
        "act_rss_after_mb": rss_mb(),
        "act_seconds": round(seconds, 2),
    }


def part_probe(args) -> dict:
    actor = make_actor()
    actor(observations(1))
    before = rss_mb()
    start = time.perf_counter()
    actor(observations(args.call_observations))
    after_first = rss_mb()
    largest = after_first
    for _ in range(args.calls - 1):
        actor(observations(args.call_observations))
        largest = max(largest, rss_mb())
    return {
        "probe_calls": args.calls,
        "probe_observations_per_call": args.call_observations,
        "probe_rss_before_mb": before,
        "probe_rss_after_first_mb": after_first,
        "probe_rss_after_mb": rss_mb(),
        "probe_rss_max_between_calls_mb": largest,
        "probe_ms_per_call": round(1000 * (time.perf_counter() - start) / args.calls, 1),
    }


def in_fresh_process(part: str, args) -> dict:
    command = [sys.executable, __file__, "--part", part, *sys.argv[1:]]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run(command, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise RuntimeError(f"{part} failed ({result.returncode}): {result.stderr.strip()[-2000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def last_logged_frame(run_dir: Path) -> int | None:
    log = run_dir / "cbdpi_BipedalWalker-v3" / "scalars" / "train" / "updates.csv"
    try:
        lines = log.read_text().splitlines()
    except OSError:
        return None
    complete = [line for line in lines if line.count(",") == 1]
    return int(float(complete[-1].split(",")[0])) if complete else None


def part_train(args) -> dict:
    overrides = args.train_overrides.split()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        command = [
            sys.executable,
            str(ROOT / "train.py"),
            "env=BipedalWalker-v3",
            *overrides,
            f"collector.total_frames={args.train_frames}",
            f"hydra.run.dir={run_dir}",
        ]
        env = dict(os.environ, PYTHONPATH=str(ROOT), WANDB_SILENT="true")
        start = time.perf_counter()
        with open(Path(tmp) / "stderr", "w+") as stderr:
            process = subprocess.Popen(command, cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=stderr)
            curve, seen = {}, None
            while True:
                # wait4, not poll: it also returns the finished process's own peak RSS
                pid, status, usage = os.wait4(process.pid, os.WNOHANG)
                if pid:
                    break
                frame, rss = last_logged_frame(run_dir), rss_mb(process.pid)
                if frame is not None and frame != seen and rss is not None:
                    curve[frame], seen = rss, frame
                time.sleep(0.5)
            process.returncode = os.waitstatus_to_exitcode(status)
            if process.returncode:
                stderr.seek(0)
                raise RuntimeError(f"train.py failed ({process.returncode}): {stderr.read().strip()[-2000:]}")
        checkpoint = sum(p.stat().st_size for p in (run_dir / "checkpoints").rglob("*") if p.is_file())
    result = {
        "train_frames": args.train_frames,
        "train_overrides": args.train_overrides or "(paper)",
        "train_rss_mb": curve,
        "train_seconds": round(time.perf_counter() - start, 1),
        "train_checkpoint_mb": round(checkpoint / 2**20, 2),
        "train_peak_rss_mb": round(usage.ru_maxrss / 1024, 1),
    }
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--observations", type=int, default=5000)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--call-observations", type=int, default=100)
    parser.add_argument("--train-frames", type=int, default=2000)
    parser.add_argument("--train-overrides", default=REDUCED)
    parser.add_argument("--part", choices=["act", "probe"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.part is not None:
        import logging

        from cbdpi.machine import tune_malloc

        tune_malloc()
        logging.getLogger("torchrl").setLevel(logging.WARNING)
        print(json.dumps(part_act(args) if args.part == "act" else part_probe(args)))
        return
    import torch

    result = {"torch": torch.__version__, "threads": torch.get_num_threads()}
    result.update(in_fresh_process("act", args))
    result.update(in_fresh_process("probe", args))
    if args.train_frames > 0:
        result.update(part_train(args))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
