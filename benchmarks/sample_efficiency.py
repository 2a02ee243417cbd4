"""Sample-efficiency grid: one train.py run per (cell, seed), resumed where it stopped; curves and a table.

    python benchmarks/sample_efficiency.py --grid pendulum [--seeds 0,1,2] [--jobs 2] [OVERRIDE ...]
    python benchmarks/sample_efficiency.py --grid bipedal --jobs 2 --until 25000  # every seed to 25k first
    python benchmarks/sample_efficiency.py --grid pendulum,ablations --dry-run    # print the commands
    python benchmarks/sample_efficiency.py --plot-only                            # plot every run under --out
    python benchmarks/sample_efficiency.py --grid bipedal --plot-only             # plot that grid's runs
    python benchmarks/sample_efficiency.py --out ~/runs --export docs/runs        # the small results, to commit

Each (env, algo, overrides) cell of a preset runs one ``train.py`` process per seed in
``<out>/<env>/<cell>/<seed>``, ``--jobs`` of them at a time. Run again, the same command goes on
where it stopped: a finished run is skipped, a checkpointed one resumed (``train.py resume=``), so
runs of many hours survive a stop of the machine up to their last checkpoint. Ctrl-C or SIGTERM
stops the runs in flight with a checkpoint each (exit status 75). Extra OVERRIDEs (e.g.
``collector.total_frames=5000``) go to every run. At the end ``cbdpi.plot`` reads the grid's runs under
``--out`` and writes ``docs/sample_efficiency.png`` and ``docs/sample_efficiency.md``. The grids
take hours on a CPU.
"""

from __future__ import annotations

import argparse
import functools
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cbdpi import plot  # noqa: E402
from cbdpi.builders import usable_cores  # noqa: E402
from cbdpi.errors import ConfigError, first_line  # noqa: E402
from cbdpi.run import EXIT_STOPPED  # noqa: E402
from cbdpi.run_dir import CHECKPOINT_DIR, LOCK_FILE, checkpoint_frames, running_pid  # noqa: E402
from cbdpi.validation import RESUME_OVERRIDES, compose_checked, validate_config  # noqa: E402


@dataclass(frozen=True)
class Cell:
    """One configuration of a grid. ``overrides`` say what it is (its directory is named after
    them); ``schedule`` how long it runs and how often it evaluates and checkpoints, settings a
    resume may change (cbdpi/validation.py), so they stay out of the name."""

    env: str
    algo: str
    overrides: tuple[str, ...] = ()
    schedule: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return cell_name(self.algo, self.overrides)


# the paper's comparison on BipedalWalker-v3 (4.2): its SAC settings (algo=sac) to 100k frames
BIPEDAL_SCHEDULE = ("collector.total_frames=100000", "eval.interval=5000")
GRIDS = {
    "pendulum": [Cell("Pendulum-v1", "cbdpi"), Cell("Pendulum-v1", "sac")],
    # the same CBDPI config with the critic fits in bf16 (precision), against "pendulum"'s fp32
    "pendulum-bf16": [Cell("Pendulum-v1", "cbdpi", ("precision=bf16",))],
    # Eq. 4's critic learning rate: 1.0 makes the target r + gamma V(s') (docs/results.md)
    "pendulum-alpha": [Cell("Pendulum-v1", "cbdpi", ("loss.alpha=1.0",))],
    "mountaincar": [Cell("MountainCarContinuous-v0", "cbdpi"), Cell("MountainCarContinuous-v0", "sac")],
    "ablations": [
        Cell("Pendulum-v1", "cbdpi", ("network.dueling=false",)),
        Cell("Pendulum-v1", "cbdpi", ("loss.stabilize=false",)),
        Cell("Pendulum-v1", "cbdpi", ("actor.kind=vae",)),
    ],
    # CBDPI with every default (the paper's 16 critics...) against the paper's SAC; 16 critics cost
    # ~0.5-0.8 s per env step on a 2-core CPU (docs/performance.md): 50k frames, a checkpoint per 2.5k
    "bipedal": [
        Cell(
            "BipedalWalker-v3",
            "cbdpi",
            ("critics=16",),
            ("collector.total_frames=50000", "eval.interval=5000", "checkpoint.interval=2500"),
        ),
        Cell("BipedalWalker-v3", "sac", (), (*BIPEDAL_SCHEDULE, "checkpoint.interval=10000")),
    ],
    # CBDPI sized for a CPU: 4 critics, batch 256, every other setting the paper's
    "bipedal-cpu": [
        Cell(
            "BipedalWalker-v3",
            "cbdpi",
            ("critics=4", "replay_buffer.batch_size=256"),
            (*BIPEDAL_SCHEDULE, "checkpoint.interval=5000"),
        ),
    ],
    # the strongest peers with rl-baselines3-zoo's tuned BipedalWalker settings (conf/algo_env/)
    "peers-bipedal": [
        Cell("BipedalWalker-v3", algo, (), (*BIPEDAL_SCHEDULE, "checkpoint.interval=10000"))
        for algo in ("tqc", "sac_zoo", "td3", "crossq")
    ],
    "peers-pendulum": [
        Cell("Pendulum-v1", algo, (), ("collector.total_frames=20000",)) for algo in ("sac_zoo", "tqc", "td3", "crossq")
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


def setting(overrides, key: str) -> str | None:
    """The value the last ``key=value`` of ``overrides`` gives, or None."""
    values = [o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0] == key]
    return values[-1] if values else None


NO_CHECKPOINT = "(a run that saved no checkpoint is there: it is moved aside)"


@dataclass
class Job:
    """One run of a cell: what to do with its directory (start, resume, skip) and the command."""

    cell: Cell
    seed: int
    run_dir: Path
    action: str  # "start" | "resume" | "skip"
    command: list[str]
    note: str = ""


@dataclass
class Planner:
    """What each run of a grid does next, from what its directory holds now: skip it (finished,
    or trained by another process), resume it from its checkpoint, or start it."""

    out: Path
    extra: tuple[str, ...] = ()  # overrides for every run
    until: int | None = None  # frames to stop at this time, at most
    threads: int | None = None
    checkout: Path = ROOT

    def __call__(self, cell: Cell, seed: int) -> Job:
        run_dir = self.out / cell.env / cell.name / str(seed)
        schedule = [*cell.schedule, *self.extra]
        frames = total_frames(cell, self.extra, self.checkout / "conf")
        if self.until is not None:
            frames = min(frames, self.until)
        # always explicit: a run stopped at an earlier --until resumes to its own length
        schedule = [o for o in schedule if o.split("=", 1)[0] != "collector.total_frames"]
        schedule.append(f"collector.total_frames={frames}")
        if self.threads is not None and setting(schedule, "threads") is None:
            schedule.append(f"threads={self.threads}")
        python = self.checkout / ".venv" / "bin" / "python"
        use_venv = python.exists() and self.checkout != ROOT
        base = [str(python) if use_venv else sys.executable, str(self.checkout / "train.py")]
        pid = running_pid(str(run_dir))
        if pid is None:
            pid = _process_naming(run_dir)
        if pid is not None:
            return Job(cell, seed, run_dir, "skip", [], f"in flight (process {pid or '?'}): left alone")
        saved = checkpoint_frames(str(run_dir))
        if saved is not None and saved >= frames:
            return Job(cell, seed, run_dir, "skip", [], f"done ({saved} frames)")
        if saved is not None:
            # the rest (the cell's overrides, extra ones such as critics=2) is the saved run's own
            resumable = [o for o in schedule if o.split("=", 1)[0] in RESUME_OVERRIDES]
            command = [*base, f"resume={run_dir}", *resumable]
            return Job(cell, seed, run_dir, "resume", command, f"from {saved} frames")
        command = [*base, f"env={cell.env}", f"algo={cell.algo}", f"seed={seed}", f"hydra.run.dir={run_dir}"]
        note = NO_CHECKPOINT if _has_files(run_dir) else ""
        return Job(cell, seed, run_dir, "start", [*command, *cell.overrides, *schedule], note)


@functools.cache  # composing takes ~0.5 s, and a grid plans each run more than once
def total_frames(cell: Cell, extra: tuple[str, ...], conf_dir: Path) -> int:
    """``collector.total_frames`` of a cell's runs, as train.py composes it (env files set their own),
    after the checks train.py makes of its command line (``ConfigError``: one line naming the setting)."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    import cbdpi.config  # noqa: F401 (registers the schema the configuration's defaults name)

    overrides = [f"env={cell.env}", f"algo={cell.algo}", *cell.overrides, *cell.schedule, *extra]
    try:
        with initialize_config_dir(config_dir=str(conf_dir.resolve()), version_base="1.3"):
            cfg = compose_checked(compose, "config", overrides)
        validate_config(cfg)
        return int(cfg.collector.total_frames)
    except ConfigError as err:
        raise ValueError(f"{cell.env} {cell.name}: {err}") from None
    except HydraException as err:  # not about a value (an unknown env=..., a malformed override): stop too
        raise ValueError(f"{cell.env} {cell.name}: {first_line(err)}") from None


def _process_naming(run_dir: Path) -> int | None:
    """A process whose command line names ``run_dir`` (``hydra.run.dir=`` or ``resume=``, relative
    to its working directory, quoted or not): a train.py of a checkout that does not lock its
    runs. Linux only (/proc); None elsewhere."""
    target = run_dir.resolve()
    for process in Path("/proc").glob("[0-9]*"):
        if int(process.name) == os.getpid():
            continue
        try:
            arguments = process.joinpath("cmdline").read_bytes().decode(errors="replace").split("\0")
            named = [a.split("=", 1)[1].strip("'\"") for a in arguments if a.startswith(("hydra.run.dir=", "resume="))]
            if named and any((process / "cwd").resolve().joinpath(path).resolve() == target for path in named):
                return int(process.name)
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return None


def _has_files(run_dir: Path) -> bool:
    return run_dir.is_dir() and any(run_dir.iterdir())


def set_aside(run_dir: Path, out: Path) -> Path:
    """Move a run directory without a checkpoint out of ``out`` (its logs would be appended to,
    and the plots would count it as a run): to ``<out>.set-aside/<env>/<cell>/<seed>-<time>``."""
    relative = run_dir.relative_to(out)
    target = (
        out.with_name(f"{out.name}.set-aside") / relative.parent / f"{run_dir.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    target.parent.mkdir(parents=True, exist_ok=True)
    run_dir.rename(target)
    return target


def say(message: str) -> None:
    """A progress line on stderr; never fails (after SIGHUP the terminal may be gone, and this
    also runs in a signal handler)."""
    try:
        print(f"sample_efficiency: {message}", file=sys.stderr, flush=True)
    except (OSError, RuntimeError):
        pass


class Queue:
    """Runs a grid's runs ``jobs`` at a time, each planned again just before it starts (another
    process may have started or finished it meanwhile). A stop signal reaches each run once, as
    SIGTERM, which train.py answers with a checkpoint."""

    def __init__(self, planner: Planner, jobs: int, log_to_files: bool):
        self.planner, self.jobs, self.log_to_files = planner, jobs, log_to_files
        self.running: dict[subprocess.Popen, Job] = {}
        self.signalled: set[subprocess.Popen] = set()
        self.failed: list[str] = []
        self.stopping = False

    def stop(self, signum, frame) -> None:
        first = not self.stopping
        self.stopping = True
        for process in list(self.running):  # first: the terminal may be gone (SIGHUP)
            self._terminate(process)
        if first:
            say(f"{signal.Signals(signum).name}: stopping the runs with a checkpoint each")

    def _terminate(self, process: subprocess.Popen) -> None:
        # once: a second signal would stop train.py at once, without a new checkpoint
        if process not in self.signalled and process.poll() is None:
            self.signalled.add(process)
            process.send_signal(signal.SIGTERM)

    def start(self, cell: Cell, seed: int) -> None:
        job = self.planner(cell, seed)
        if self.stopping:  # the signal came while it was being planned
            return
        if job.action == "skip":
            say(f"skip {job.run_dir}: {job.note}")
            return
        if job.note == NO_CHECKPOINT:
            moved = set_aside(job.run_dir, self.planner.out)
            say(f"{job.run_dir} had no checkpoint: moved to {moved}")
        output = None
        if self.log_to_files:
            job.run_dir.parent.mkdir(parents=True, exist_ok=True)
            output = open(job.run_dir.parent / f"{job.seed}.out", "a")
        say(f"{job.action} {job.run_dir} {job.note}".rstrip())
        # its own process group: a Ctrl-C in the terminal reaches the grid only, which passes it on once
        process = subprocess.Popen(
            job.command, cwd=self.planner.checkout, stdout=output, stderr=output, start_new_session=True
        )
        if output is not None:
            output.close()
        self.running[process] = job
        if self.stopping:  # the signal came while it was being started
            self._terminate(process)

    def reap(self) -> None:
        for process, job in list(self.running.items()):
            status = process.poll()
            if status is None:
                continue
            del self.running[process]
            self.signalled.discard(process)
            if status == 0:
                say(f"finished {job.run_dir}")
            elif status == EXIT_STOPPED and self.stopping:
                say(f"stopped {job.run_dir} with a checkpoint")
            elif status == -signal.SIGTERM and self.stopping:  # still building: nothing new to save
                say(f"stopped {job.run_dir} before it trained")
            else:
                self.failed.append(f"{job.run_dir} (exit status {status})")
                say(f"failed: {self.failed[-1]}")

    def run(self, pending: list[tuple[Cell, int]]) -> int:
        stop_signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        handlers = {s: signal.signal(s, self.stop) for s in stop_signals}
        try:
            while (pending and not self.stopping) or self.running:
                while pending and not self.stopping and len(self.running) < self.jobs:
                    self.start(*pending.pop(0))
                time.sleep(0.5)
                self.reap()
        finally:
            for s, handler in handlers.items():
                signal.signal(s, handler)
        return EXIT_STOPPED if self.stopping else 0


# what a run directory holds that is worth keeping in a repository: logs, configs, summaries
RESULT_SUFFIXES = (".csv", ".json", ".yaml", ".log")
NOT_RESULTS = (CHECKPOINT_DIR, "replay_buffer", "wandb", LOCK_FILE)


def export_results(out: Path, dest: Path) -> int:
    """Copy the small results of every run under ``out`` to ``dest``, laid out the same (so that
    ``cbdpi.plot`` reads them there): no checkpoint, buffer, lock or wandb files. Returns the
    number of files copied."""
    copied = 0
    for path in sorted(out.rglob("*")):
        relative = path.relative_to(out)
        if not path.is_file() or path.suffix not in RESULT_SUFFIXES:
            continue
        if any(part in NOT_RESULTS for part in relative.parts):
            continue
        target = dest / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
        copied += 1
    return copied


def _grids(value: str) -> list[str]:
    names = [name for name in value.split(",") if name]
    unknown = [name for name in names if name not in GRIDS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown preset {unknown or value!r}; choose from {', '.join(GRIDS)}")
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--grid",
        type=_grids,
        default=None,
        help=f"preset(s), comma-separated: {', '.join(GRIDS)}; default: pendulum (--plot-only without --cells: "
        "every run under --out)",
    )
    parser.add_argument(
        "--cells",
        default=None,
        help="run only these cells of the grid, comma-separated, by their directory names (e.g. sac); default: all",
    )
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (one run each)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "runs", help="where the runs go")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (each gets cores/jobs threads)")
    parser.add_argument(
        "--until",
        type=int,
        default=None,
        help="run every run to at most this many frames now (e.g. every seed to 25k first)",
    )
    parser.add_argument(
        "--checkout",
        type=Path,
        default=ROOT,
        help="run train.py of this checkout (and its .venv), e.g. one pinned for long runs",
    )
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    parser.add_argument(
        "--plot-only",
        action="store_true",
        help="run nothing; plot the grid's runs under --out (without --grid and --cells: all of them)",
    )
    parser.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="DIR",
        help="run nothing; copy the runs' small results under --out (CSV logs, configs, summaries) to DIR",
    )
    parser.add_argument("--png", type=Path, default=ROOT / "docs" / "sample_efficiency.png")
    parser.add_argument("--table", type=Path, default=ROOT / "docs" / "sample_efficiency.md")
    parser.add_argument(
        "--steps",
        action="append",
        default=[],
        help="env steps of the table's columns, e.g. 2000,5000,15000, or ENV=... for one env (repeatable)",
    )
    parser.add_argument("overrides", nargs="*", help="extra train.py overrides for every run")
    args = parser.parse_args(argv)
    if not re.fullmatch(r"\d+(,\d+)*", args.seeds):
        parser.error(f"--seeds {args.seeds!r}: expected comma-separated integers, e.g. 0,1,2")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    if args.until is not None and args.until < 1:
        parser.error("--until must be >= 1")
    if not (args.checkout / "train.py").is_file():
        parser.error(f"--checkout {str(args.checkout)!r}: no train.py there")
    out, checkout = args.out.resolve(), args.checkout.resolve()
    if args.export is not None:
        copied = export_results(out, args.export.resolve())
        print(f"sample_efficiency: {copied} files of the runs under {out} copied to {args.export}", file=sys.stderr)
        return 0

    cells = [cell for grid in args.grid or ["pendulum"] for cell in GRIDS[grid]]
    if args.cells is not None:
        chosen = args.cells.split(",")
        names = list(dict.fromkeys(cell.name for cell in cells))
        if unknown := [name for name in chosen if name not in names]:
            message = f"--cells {','.join(unknown)!r}: not a cell of --grid; its cells: {', '.join(names)}"
            print(f"sample_efficiency: error: {message}", file=sys.stderr)
            return 2
        cells = [cell for cell in cells if cell.name in chosen]
    status = 0
    if not args.plot_only:
        threads = max(1, usable_cores() // args.jobs) if args.jobs > 1 else None  # no oversubscription
        planner = Planner(out, tuple(args.overrides), args.until, threads, checkout)
        runs = [(cell, int(seed)) for cell in cells for seed in args.seeds.split(",")]
        try:  # every cell's configuration composes, before anything starts
            for cell in dict.fromkeys(cell for cell, _ in runs):
                total_frames(cell, planner.extra, checkout / "conf")
        except ValueError as err:
            print(f"sample_efficiency: error: {err}", file=sys.stderr)
            return 2
        if args.dry_run:
            for job in (planner(cell, seed) for cell, seed in runs):
                if job.action == "skip":
                    print(f"sample_efficiency: skip {job.run_dir}: {job.note}", file=sys.stderr)
                    continue
                print(shlex.join(job.command))
                if job.note == NO_CHECKPOINT:
                    print(f"sample_efficiency: {job.run_dir} {job.note}", file=sys.stderr)
            return 0
        queue = Queue(planner, args.jobs, log_to_files=args.jobs > 1)
        status = queue.run(runs)
        if queue.failed:
            failed = "\n  ".join(queue.failed)
            print(f"sample_efficiency: {len(queue.failed)} run(s) failed:\n  {failed}", file=sys.stderr)
            return 1
        if status == EXIT_STOPPED:
            print("sample_efficiency: stopped; the same command continues the runs", file=sys.stderr)
            return status

    # the grid's own cells, not whatever else --out holds (another grid's runs would join its figure)
    if args.plot_only and args.grid is None and args.cells is None:
        plot_paths = [out]
    else:
        plot_paths = [path for path in dict.fromkeys(out / cell.env / cell.name for cell in cells) if path.is_dir()]
    if not plot_paths:
        names = ", ".join(dict.fromkeys(f"{cell.env}/{cell.name}" for cell in cells))
        print(f"sample_efficiency: error: no run of {names} under {out}", file=sys.stderr)
        return 2
    plot_args = [*map(str, plot_paths), "--out", str(args.png), "--table", str(args.table)]
    plot_args += [a for steps in args.steps for a in ("--steps", steps)]
    plot_args += ["--threshold", ",".join(f"{env}={value:g}" for env, value in THRESHOLDS.items())]
    plot_args += ["--train-threshold", ",".join(f"{env}={value:g}" for env, value in TRAIN_THRESHOLDS.items())]
    crossings = [f"{env}={value:g}" for env, values in TRAIN_CROSSINGS.items() for value in values]
    plot_args += ["--train-crossing", ",".join(crossings), "--per-seed"]
    status = plot.main(plot_args)
    if status == 0 and "## BipedalWalker-v3" in args.table.read_text():
        with open(args.table, "a") as f:
            f.write(PUBLISHED)
    return status


if __name__ == "__main__":
    sys.exit(main())
