"""The characterisation's runs, in order, continued from wherever they stand: one command to start
or continue them after a stop or on a new machine (docs/experiments.md).

Per tuning env: its study (20 trials x 3 seeds, ``conf/search/cbdpi_<env>.yaml``), then its
follow-ups: the best trial on five fresh seeds and the sensitivity sweeps of the two settings that
explain most of the return. The runs are a pinned checkout's (``--checkout``, its ``.venv``); the
follow-ups' arguments come from this checkout's ``python -m cbdpi.study``, which reads the finished
study, and are written once to ``<sweep dir>/sensitivity_arguments.txt`` so that a continued run
repeats the same sweeps. Every step is continued by the study's storage or ``resume=auto``: a
complete step returns at once, a stopped one loses only its runs' progress since their last
checkpoint.

The held-out check (``conf/experiment/heldout.yaml``) runs from a checkout of its own, one that has
that file: ``--heldout-peers`` (TQC and the zoo's SAC, which need no rule) and ``--heldout-cbdpi``
(CBDPI with the rule: a checkout of the commit the rule was fixed at), after the studies, into
``<runs>/heldout``; the latter then runs BipedalWalker-v3 to 100k with the rule
(``conf/experiment/heldout_bipedal.yaml``) into ``<runs>/heldout_bipedal``.

    python benchmarks/characterisation.py --checkout ~/cbdpi-study --runs ~/cbdpi-runs
    python benchmarks/characterisation.py --checkout ~/cbdpi-study --runs ~/cbdpi-runs --dry-run
    python benchmarks/characterisation.py --checkout ~/cbdpi-study --runs ~/cbdpi-runs --env LunarLanderContinuous-v3 \
        --heldout-peers ~/cbdpi-heldout
    pkill -TERM -f benchmarks/characterisation.py   # a stop: the runs in flight save a checkpoint, nothing else starts

Started with ``setsid``, the command and everything it launches share one session: its SIGTERM
reaches only its own runs.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# env -> overrides every run of its study takes on top of conf/search/cbdpi_<env>.yaml.
# LunarLanderContinuous-v3 at 7500 frames a seed: its study then costs about 8 core-hours, the
# budget a study is sized to (10000 frames would take about 11).
TUNING_ENVS: dict[str, tuple[str, ...]] = {
    "Pendulum-v1": (),
    "InvertedPendulum-v5": (),
    "LunarLanderContinuous-v3": ("collector.total_frames=7500",),
}
# env -> settings swept around the best trial besides the two most important: on
# InvertedPendulum-v5, rho 30 left CBDPI pushing the pole down in 3 steps where rho 4 and 1
# learned (one seed each, docs/results.md), so its sweep is run whatever the importances say.
EXTRA_SENSITIVITY: dict[str, tuple[str, ...]] = {"InvertedPendulum-v5": ("loss.rho",)}
FRESH_SEEDS = "3,4,5,6,7"
SENSITIVITY_TOP = 2
JOBS_AT_ONCE = "hydra.launcher.n_jobs=2"
HELDOUT_ALGOS = {"heldout_peers": "tqc,sac_zoo", "heldout_cbdpi": "cbdpi"}
HELDOUT_NEEDS = {
    "heldout_peers": "conf/experiment/heldout.yaml",
    "heldout_cbdpi": "conf/experiment/heldout_bipedal.yaml",
}
ARGUMENTS_FILE = "sensitivity_arguments.txt"
STOPPED = 75  # the exit status of a stopped run (train.py's), here of a stopped characterisation
_stopping = False


def _stop(signum, frame) -> None:
    """SIGTERM: the runs of the step in flight are signalled in turn (each saves a checkpoint and
    exits 75; joblib's workers, not the Hydra process that waits for them), and no step starts
    after it. Only the processes of this command's session: another grid on the machine runs on."""
    global _stopping
    _stopping = True
    print("characterisation: stopping: the runs in flight save a checkpoint", file=sys.stderr, flush=True)
    subprocess.run(["pkill", "-TERM", "-s", str(os.getsid(0)), "-f", "popen_loky_posix"], check=False)


def sweep_dir(runs: Path, env: str) -> Path:
    return runs / f"search_cbdpi_{env}"


def launcher(checkout: Path) -> str:
    """``parallel`` (a stop loses nothing, docs/running.md), or Hydra's joblib in a checkout older
    than it (a stop can cost one of two runs its minutes since its last checkpoint)."""
    has_parallel = (checkout / "conf" / "hydra" / "launcher" / "parallel.yaml").is_file()
    return "hydra/launcher=parallel" if has_parallel else "hydra/launcher=joblib"


def train_command(checkout: Path, arguments: list[str]) -> list[str]:
    """The pinned checkout's ``train.py -m``, two runs at a time, at a lower priority than
    interactive work on the same machine."""
    python = str(checkout / ".venv" / "bin" / "python")
    return ["nice", "-n", "5", python, "train.py", "-m", *arguments, launcher(checkout), JOBS_AT_ONCE]


def study_command(checkout: Path, runs: Path, env: str) -> list[str]:
    arguments = [f"+search=cbdpi_{env}", *TUNING_ENVS[env], f"hydra.sweep.dir={sweep_dir(runs, env)}"]
    return train_command(checkout, arguments)


def heldout_commands(checkout: Path, runs: Path, stage: str) -> list[list[str]]:
    """A held-out stage's sweeps: Hopper-v5 and Swimmer-v5 for its algorithms, and for CBDPI
    BipedalWalker-v3 to 100k after them."""
    algos = HELDOUT_ALGOS[stage]
    arguments = ["+experiment=heldout", f"hydra.sweeper.params.algo={algos}", f"hydra.sweep.dir={runs / 'heldout'}"]
    commands = [train_command(checkout, arguments)]
    if stage == "heldout_cbdpi":
        bipedal = ["+experiment=heldout_bipedal", f"hydra.sweep.dir={runs / 'heldout_bipedal'}"]
        commands.append(train_command(checkout, bipedal))
    return commands


def checked_checkout(parser, option: str, path: Path, dry_run: bool, needs: str = "train.py") -> Path:
    """``path`` resolved, or the parser's one-line error naming ``option``."""
    resolved = path.expanduser().resolve()
    if not (resolved / needs).is_file():
        parser.error(f"{option} {path}: no {needs} there")
    if not dry_run and not (resolved / ".venv" / "bin" / "python").is_file():
        parser.error(f"{option} {path}: no .venv/bin/python there (docs/experiments.md installs it)")
    return resolved


def followup_arguments(runs: Path, env: str) -> list[list[str]] | None:
    """The follow-ups' arguments, one list per sweep, once written; None before. Split at
    whitespace only: the quotes ``cbdpi.study`` puts around a value are Hydra's, kept for it."""
    path = sweep_dir(runs, env) / ARGUMENTS_FILE
    lines = path.read_text().splitlines() if path.is_file() else []
    return [line.split() for line in lines if line.strip()] or None


def write_followup_arguments(runs: Path, env: str) -> list[list[str]]:
    """Ask this checkout's ``cbdpi.study`` for the follow-ups of the finished study, once."""
    sweep = sweep_dir(runs, env)
    study = [sys.executable, "-m", "cbdpi.study", str(sweep)]
    asks = [["--fresh-seeds", FRESH_SEEDS], ["--sensitivity-top", str(SENSITIVITY_TOP)]]
    asks += [["--sensitivity", setting] for setting in EXTRA_SENSITIVITY.get(env, ())]
    lines = []
    for extra in asks:
        out = subprocess.run([*study, *extra], cwd=ROOT, capture_output=True, text=True, check=True)
        # a setting among the most important is swept once
        lines += [line for line in out.stdout.splitlines() if line.strip() and line not in lines]
    staging = sweep / (ARGUMENTS_FILE + ".tmp")
    staging.write_text("\n".join(lines) + "\n")
    staging.replace(sweep / ARGUMENTS_FILE)
    return [line.split() for line in lines]


def announce(what: str) -> None:
    print(f"characterisation: {what} at {time.strftime('%H:%M', time.gmtime())} UTC", flush=True)


def run_step(command: list[str], checkout: Path, dry_run: bool) -> bool:
    print("  " + shlex.join(command), flush=True)
    if dry_run:
        return True
    ok = subprocess.run(command, cwd=checkout, stdin=subprocess.DEVNULL).returncode == 0
    if _stopping:
        announce("stopped")
        sys.exit(STOPPED)
    return ok


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", type=Path, required=True, help="the pinned checkout whose train.py runs")
    parser.add_argument("--runs", type=Path, required=True, help="the folder of the sweep directories")
    parser.add_argument("--env", choices=list(TUNING_ENVS), action="append", help="only these envs (default: all)")
    parser.add_argument("--heldout-peers", type=Path, metavar="CHECKOUT", help="then the held-out peers' runs from it")
    parser.add_argument(
        "--heldout-cbdpi", type=Path, metavar="CHECKOUT", help="then held-out CBDPI's from it (the rule's commit)"
    )
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run none")
    args = parser.parse_args(argv)
    checkout = checked_checkout(parser, "--checkout", args.checkout, args.dry_run)
    heldout = {
        stage: checked_checkout(parser, f"--{stage.replace('_', '-')}", path, args.dry_run, HELDOUT_NEEDS[stage])
        for stage in HELDOUT_ALGOS
        if (path := getattr(args, stage)) is not None
    }
    runs = args.runs.expanduser().resolve()
    signal.signal(signal.SIGTERM, _stop)
    for env in args.env or list(TUNING_ENVS):
        announce(f"study {env}")
        if not run_step(study_command(checkout, runs, env), checkout, args.dry_run):
            print(f"characterisation: the {env} study stopped before its last trial; run this again", file=sys.stderr)
            return 1
        followups = followup_arguments(runs, env)
        if followups is None and args.dry_run:
            print(
                f"  (the follow-ups of {env}: written to {sweep_dir(runs, env) / ARGUMENTS_FILE} once its study is complete)"
            )
            continue
        for arguments in followups or write_followup_arguments(runs, env):
            where = next((a for a in arguments if a.startswith("hydra.sweep.dir=")), "")
            announce(f"follow-up {env}: {Path(where.partition('=')[2]).name}")
            if not run_step(train_command(checkout, arguments), checkout, args.dry_run):
                print("characterisation: a run of that sweep failed (its summary.json says why)", file=sys.stderr)
    for stage, stage_checkout in heldout.items():
        announce(stage.replace("_", " "))
        for command in heldout_commands(stage_checkout, runs, stage):
            if not run_step(command, stage_checkout, args.dry_run):
                print("characterisation: a held-out run failed (its summary.json says why)", file=sys.stderr)
    announce("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
