"""Sample-efficiency grid: train.py Hydra multiruns over seeds, then curves and a table.

    python benchmarks/sample_efficiency.py --grid pendulum [--seeds 0,1,2] [--jobs 3] [OVERRIDE ...]
    python benchmarks/sample_efficiency.py --grid pendulum,ablations --dry-run   # print the commands
    python benchmarks/sample_efficiency.py --plot-only                           # plot what --out holds

Each (env, algo, overrides) cell of a preset is one ``python train.py -m ... seed=0,1,2`` sweep
into ``<out>/<env>/<cell>/<job>``; extra OVERRIDEs (e.g. ``collector.total_frames=5000``) go to
every command. At the end ``cbdpi.plot`` reads everything under ``--out`` and writes
``docs/sample_efficiency.png`` and ``docs/sample_efficiency.md``. The grids take hours on a CPU.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cbdpi import plot  # noqa: E402

# preset -> cells (env, algo, overrides)
GRIDS = {
    "pendulum": [("Pendulum-v1", "cbdpi", ()), ("Pendulum-v1", "sac", ())],
    # the same CBDPI config with the critic fits in bf16 (precision), against "pendulum"'s fp32
    "pendulum-bf16": [("Pendulum-v1", "cbdpi", ("precision=bf16",))],
    # Eq. 4's critic learning rate: 1.0 makes the target r + gamma V(s') (docs/results.md)
    "pendulum-alpha": [("Pendulum-v1", "cbdpi", ("loss.alpha=1.0",))],
    "mountaincar": [("MountainCarContinuous-v0", "cbdpi", ()), ("MountainCarContinuous-v0", "sac", ())],
    "ablations": [
        ("Pendulum-v1", "cbdpi", ("network.dueling=false",)),
        ("Pendulum-v1", "cbdpi", ("loss.stabilize=false",)),
        ("Pendulum-v1", "cbdpi", ("actor.kind=vae",)),
    ],
    # the paper's comparison (4.2): CBDPI with every default (16 critics...) against the paper's SAC
    "bipedal": [
        ("BipedalWalker-v3", "cbdpi", ("critics=16",)),
        ("BipedalWalker-v3", "sac", ()),
    ],
}
THRESHOLDS = {"Pendulum-v1": -200.0, "MountainCarContinuous-v0": 90.0}
# smoothed training return: "stops being very bad" (-100: no longer falling at once), 0, "walks" (100)
TRAIN_CROSSINGS = {"BipedalWalker-v3": (-100.0, 0.0, 100.0)}
# Published BipedalWalker-v3 numbers, not measured here: rl-baselines3-zoo's benchmark table and
# its trained agents' evaluation logs (deterministic evaluation returns).
PUBLISHED = """
Published numbers for BipedalWalker-v3 (not measured here; rl-baselines3-zoo, deterministic evaluation):

| source | algorithm | return | at env steps |
|---|---|---|---|
| rl-baselines3-zoo benchmark | SAC | 297.7 ± 33.1 | 500k |
| rl-baselines3-zoo benchmark | TQC | 329.8 | 500k |
| rl-baselines3-zoo trained agent | TQC | first evaluation ≥ 300 | ~60k |
| rl-baselines3-zoo trained agent | SAC | first evaluation ≥ 290 | ~430k |
"""
# a training episode returning > 0 reached the goal (action costs total at most 99.9 in 999 steps)
TRAIN_THRESHOLDS = {"MountainCarContinuous-v0": 0.0}


def cell_name(algo: str, overrides) -> str:
    """A directory name for a cell: ``cbdpi``, ``cbdpi_network.dueling_false``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", "_".join([algo, *overrides]))


def commands(grids, seeds: str, out: Path, jobs: int = 1, extra=()) -> list[list[str]]:
    """One train.py multirun command per cell of the presets ``grids``, in order."""
    launcher = []
    if jobs > 1:
        launcher = ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}"]
        if not any(o.split("=", 1)[0] == "threads" for o in extra):
            launcher.append(f"threads={max(1, (os.cpu_count() or 1) // jobs)}")  # no oversubscription
    cmds = []
    for grid in grids:
        for env, algo, overrides in GRIDS[grid]:
            sweep_dir = out / env / cell_name(algo, overrides)
            cmds.append(
                [
                    sys.executable,
                    str(ROOT / "train.py"),
                    "-m",
                    f"env={env}",
                    f"algo={algo}",
                    f"seed={seeds}",
                    f"hydra.sweep.dir={sweep_dir}",
                    *overrides,
                    *launcher,
                    *extra,
                ]
            )
    return cmds


def _grids(value: str) -> list[str]:
    names = [name for name in value.split(",") if name]
    unknown = [name for name in names if name not in GRIDS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown preset {unknown or value!r}; choose from {', '.join(GRIDS)}")
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--grid", type=_grids, default=["pendulum"], help=f"preset(s), comma-separated: {', '.join(GRIDS)}"
    )
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (one sweep job each)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "runs", help="where the runs go")
    parser.add_argument("--jobs", type=int, default=1, help="parallel jobs per sweep (Hydra's joblib launcher)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--plot-only", action="store_true", help="run nothing; plot what --out holds")
    parser.add_argument("--png", type=Path, default=ROOT / "docs" / "sample_efficiency.png")
    parser.add_argument("--table", type=Path, default=ROOT / "docs" / "sample_efficiency.md")
    parser.add_argument(
        "--steps",
        action="append",
        default=[],
        help="env steps of the table's columns, e.g. 2000,5000,15000, or ENV=... for one env (repeatable)",
    )
    parser.add_argument("overrides", nargs="*", help="extra train.py overrides for every command")
    args = parser.parse_args(argv)
    if not re.fullmatch(r"\d+(,\d+)*", args.seeds):
        parser.error(f"--seeds {args.seeds!r}: expected comma-separated integers, e.g. 0,1,2")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    out = args.out.resolve()

    failed = []
    if not args.plot_only:
        for cmd in commands(args.grid, args.seeds, out, args.jobs, args.overrides):
            if args.dry_run:
                print(shlex.join(cmd))
                continue
            print(f"sample_efficiency: running {shlex.join(cmd[1:])}", file=sys.stderr, flush=True)
            if subprocess.run(cmd, cwd=ROOT).returncode != 0:
                failed.append(shlex.join(cmd[1:]))
                print(f"sample_efficiency: failed: {failed[-1]}", file=sys.stderr)
        if args.dry_run:
            return 0

    plot_args = [str(out), "--out", str(args.png), "--table", str(args.table)]
    plot_args += [a for steps in args.steps for a in ("--steps", steps)]
    plot_args += ["--threshold", ",".join(f"{env}={value:g}" for env, value in THRESHOLDS.items())]
    plot_args += ["--train-threshold", ",".join(f"{env}={value:g}" for env, value in TRAIN_THRESHOLDS.items())]
    crossings = [f"{env}={value:g}" for env, values in TRAIN_CROSSINGS.items() for value in values]
    plot_args += ["--train-crossing", ",".join(crossings)]
    status = plot.main(plot_args)
    if status == 0 and "## BipedalWalker-v3" in args.table.read_text():
        with open(args.table, "a") as f:
            f.write(PUBLISHED)
    if failed:
        print(f"sample_efficiency: {len(failed)} sweep(s) failed:\n  " + "\n  ".join(failed), file=sys.stderr)
        return 1
    return status


if __name__ == "__main__":
    sys.exit(main())
