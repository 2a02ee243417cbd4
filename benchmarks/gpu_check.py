"""Everything a GPU machine must show, in one call of under ~8 minutes: writes one JSON line per
check to ``$OUT/gpu_check.jsonl`` (and prints it), so that a short loan of a GPU is enough.

    python benchmarks/gpu_check.py              # on the GPU machine ($OUT: where results go)
    python benchmarks/gpu_check.py --dry-run    # anywhere: what it would run, nothing needs CUDA

Checks, each with its own time limit, each reported even where one before it failed:
1. ``gpu_tests``: the test suite's ``gpu``-marked tests (tests/test_gpu.py): the update on CUDA
   against the CPU's on the same batch and draws, exact resume, determinism, the device buffer;
2. ``update_ms``: the paper's update (16 critics, batch 512, 10 gradient steps) on CUDA in fp32,
   TF32 and bf16, with the fraction of the GPU's measured matmul peak (``update_step.update_flops``);
3. ``train``: ``train.py env=BipedalWalker-v3 critics=16 device=cuda replay_buffer.device=auto``
   for 3000 frames: ms per env step after the warm-up and compilation, from its progress lines.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRAIN = [
    "env=BipedalWalker-v3",
    "critics=16",
    "device=cuda",
    "replay_buffer.device=auto",
    "collector.total_frames=3000",
    "eval.interval=0",
    "checkpoint.interval=0",
    "logger.log_interval=250",
]
CHECKS = {
    "gpu_tests": (f"{sys.executable} -m pytest -q -m gpu tests/test_gpu.py", 200),
    "update_ms": ("in-process: fp32, tf32, bf16 updates and matmul peaks", 100),
    "train": (f"{sys.executable} train.py {' '.join(TRAIN)} hydra.run.dir=$OUT/train", 180),
}


def report(out: Path, name: str, **fields) -> dict:
    line = {"check": name, **fields}
    print(json.dumps(line), flush=True)
    with open(out / "gpu_check.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")
    return line


def gpu_tests(out: Path, limit: int) -> dict:
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-m", "gpu", "-p", "no:cacheprovider", "tests/test_gpu.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=limit,
    )
    (out / "gpu_tests.log").write_text(result.stdout + result.stderr)
    return {"ok": result.returncode == 0, "rc": result.returncode, "tail": result.stdout.strip().splitlines()[-1:]}


def _cuda_ms(fn, repeats: int) -> float:
    import torch

    fn()
    torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    torch.cuda.synchronize()
    return (time.perf_counter() - start) / repeats * 1e3


def update_ms(out: Path, limit: int) -> dict:
    import torch

    from benchmarks.update_step import update_flops
    from cbdpi.algo.actor import DiscriminatorNetwork
    from cbdpi.algo.box import ActionBox
    from cbdpi.algo.critics import CriticEnsemble
    from cbdpi.algo.loss import CBDPILoss
    from cbdpi.algo.reference import random_batch
    from cbdpi.algo.updater import CBDPIUpdater
    from cbdpi.algo.vae import ConditionalVAE

    nc, n, obs, act, hidden = 16, 512, 24, 4, 256
    batch = random_batch(nc, n, obs, act, terminated=0.01, device="cuda")
    gflop = update_flops(nc, n, obs, act, hidden)["total"] / 1e9
    result = {"gflop_per_update": round(gflop, 2), "gpu": torch.cuda.get_device_name()}
    size = 8192
    a, b = torch.randn(size, size, device="cuda"), torch.randn(size, size, device="cuda")
    for mode, tf32, dtype, precision in (
        ("fp32", False, torch.float32, "fp32"),
        ("tf32", True, torch.float32, "fp32"),
        ("bf16", False, torch.bfloat16, "bf16"),
    ):
        torch.backends.cuda.matmul.allow_tf32 = tf32
        x, y = a.to(dtype), b.to(dtype)
        peak = 2 * size**3 / (_cuda_ms(lambda x=x, y=y: torch.mm(x, y), 10) / 1e3) / 1e9
        torch.manual_seed(0)
        box = ActionBox(-torch.ones(act), torch.ones(act))
        loss = CBDPILoss(
            DiscriminatorNetwork(obs, act, [hidden]),
            CriticEnsemble(nc, obs, act, [hidden], rho=4.0),
            ConditionalVAE(obs, box, [hidden], latent_dim=8),
            box,
            compile=True,
        ).to("cuda")
        updater = CBDPIUpdater(loss, batch_size=n, compile=True, precision=precision)
        start = time.perf_counter()
        updater.update(batch)
        updater.update(batch)
        compile_s = time.perf_counter() - start
        ms = _cuda_ms(lambda updater=updater: updater.update(batch), 10)
        result[mode] = {
            "ms": round(ms, 2),
            "compile_s": round(compile_s, 1),
            "matmul_peak_tflops": round(peak / 1e3, 1),
            "fraction_of_peak": round(gflop / (ms / 1e3) / peak, 4),
        }
    torch.backends.cuda.matmul.allow_tf32 = False
    return result


PROGRESS = re.compile(r"^\[(\S+ \S+)\]\[cbdpi\]\[INFO\] - frame (\d+)/")


def train(out: Path, limit: int) -> dict:
    run_dir = out / "train"
    command = [sys.executable, "train.py", *TRAIN, f"hydra.run.dir={run_dir}"]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=limit)
    points = []
    log = run_dir / "train.log"
    for line in log.read_text().splitlines() if log.is_file() else []:
        if match := PROGRESS.match(line):
            stamp = datetime.strptime(match.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp()
            points.append((int(match.group(2)), stamp))
    steady = [p for p in points if p[0] >= 2000]  # past the 1000 random frames and the first compiled updates
    ms = None
    if len(steady) >= 2:
        (f0, t0), (f1, t1) = steady[0], steady[-1]
        ms = round((t1 - t0) / (f1 - f0) * 1e3, 2)
    return {"ok": result.returncode == 0, "rc": result.returncode, "ms_per_env_step": ms, "target_ms": 10}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dry-run", action="store_true", help="print what would run; needs no GPU")
    parser.add_argument("--only", default=None, help="comma-separated checks to run (default: all)")
    args = parser.parse_args(argv)
    chosen = args.only.split(",") if args.only else list(CHECKS)
    if unknown := [c for c in chosen if c not in CHECKS]:
        parser.error(f"--only {','.join(unknown)}: not a check; the checks: {', '.join(CHECKS)}")
    if args.dry_run:
        for name in chosen:
            what, limit = CHECKS[name]
            print(json.dumps({"check": name, "would_run": what, "time_limit_s": limit}))
        return 0
    import torch

    if not torch.cuda.is_available():
        print("gpu_check: error: no CUDA GPU here (--dry-run shows what would run)", file=sys.stderr)
        return 2
    out = Path(os.environ.get("OUT", ROOT / "gpu_check_out"))
    out.mkdir(parents=True, exist_ok=True)
    status = 0
    for name in chosen:
        start = time.perf_counter()
        try:
            fields = globals()[name](out, CHECKS[name][1])
        except Exception as err:  # one check's failure must not hide the others' results
            fields = {"ok": False, "error": f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"}
        fields["seconds"] = round(time.perf_counter() - start, 1)
        status |= 0 if report(out, name, **fields).get("ok", True) else 1
    return status


if __name__ == "__main__":
    sys.exit(main())
