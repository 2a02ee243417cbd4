"""Learning curves and a results table from train.py run directories.

    python -m cbdpi.plot RUN_DIRS... --out docs/curves.png --table docs/table.md \\
        --threshold Pendulum-v1=-200 --steps 5000,10000,15000 \\
        --steps MountainCarContinuous-v0=5000,20000 --train-threshold MountainCarContinuous-v0=0

Each argument is a run directory (``config.yaml`` + ``summary.json``, as train.py writes them) or
a folder searched recursively for them (a Hydra multirun sweep, ``benchmarks/runs``). A run is
labelled by its ``algo`` plus the command-line overrides that change the experiment (not the
seed, Hydra, logging, threads, compile, checkpoint or run-length settings), so the seeds of one
setting group together: ``cbdpi``, ``cbdpi network.dueling=false``, ``sac``. Curves and table
give the deterministic evaluation return, mean and std (over seeds, ddof=0), per env and label,
and the training episodes' return smoothed over a trailing window of episodes (``--train-window``,
x = the env step at which each episode ended), the paper's Figure 1 quantity, and the share of
those episodes that the env ended before its time limit (a fall, a crash, a goal reached): what
tells "stopped falling" from "falls less badly" where returns alone cannot. ``--per-seed`` adds
a table with each run's own numbers, which a mean and std over a few seeds hide.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from omegaconf import OmegaConf

# override keys (or key prefixes, ending in ".") that do not change what a run measures
IGNORED_OVERRIDES = (
    "seed",
    "env",
    "algo",
    "threads",
    "compile",
    "collector.total_frames",
    "replay_buffer.memmap",
    "hydra.",
    "hydra/",
    "logger.",
    "checkpoint.",
    "eval.interval",  # how often a run is measured, not what it learns
    "resume",
    "experiment",  # the grid a run belongs to (conf/experiment/): its cells' settings are overrides of their own
)
DEFAULT_FRACTIONS = (0.25, 0.5, 0.75, 1.0)
DEFAULT_TRAIN_WINDOW = 10  # episodes


class NoRunsError(FileNotFoundError):
    """No run directory with evaluation returns was found."""


@dataclass
class Run:
    path: Path
    env: str
    label: str
    seed: int | None
    steps: np.ndarray  # env steps of the deterministic evaluations, increasing
    returns: np.ndarray  # mean deterministic return at those steps
    seconds: float | None  # wall time from summary.json (None: run not finished)
    # (env step, return) of every training episode, from the CSV log (empty: not logged as CSV)
    train_episodes: tuple[tuple[float, float], ...] = ()
    # the env steps the run has reached: summary.json's, or, for a run still in flight, its last
    # logged step (None: unknown, no limit)
    frames: float | None = None
    # (env step, 1.0 or 0.0) of every training episode: ended by the env rather than by its time
    # limit (empty: neither logged nor derivable, see ``_terminations``)
    train_terminated: tuple[tuple[float, float], ...] = ()

    @property
    def ended_early(self) -> bool:
        """Whether any training episode was ended by the env (never, e.g., on Pendulum: no column)."""
        return any(ended for _, ended in self.train_terminated)

    def first_train_step_reaching(self, threshold: float) -> int | None:
        """The env step at which the first training episode with return >= ``threshold`` ended."""
        return next((int(step) for step, value in self.train_episodes if value >= threshold), None)

    def smoothed_train(self, window: int = DEFAULT_TRAIN_WINDOW) -> tuple[np.ndarray, np.ndarray]:
        """(env steps, returns): the mean of each run of ``window`` consecutive training episodes,
        at the step the last of them ended; full windows only, so one lucky early episode cannot
        make the curve cross a threshold."""
        return _trailing_means(self.train_episodes, window)

    def smoothed_train_at(self, step: float, window: int = DEFAULT_TRAIN_WINDOW) -> float | None:
        """The smoothed training return at ``step`` (the last full window ended by then); None
        before the first full window or past the steps the run has reached."""
        return self._at(self.smoothed_train(window), step)

    def terminated_share_at(self, step: float, window: int = DEFAULT_TRAIN_WINDOW) -> float | None:
        """The share of the last ``window`` training episodes ended by ``step`` that the env ended
        before its time limit; None as for ``smoothed_train_at``, or when not known."""
        return self._at(_trailing_means(self.train_terminated, window), step)

    def _at(self, curve: tuple[np.ndarray, np.ndarray], step: float) -> float | None:
        if self.frames is not None and step > self.frames:
            return None
        steps, values = curve
        index = np.searchsorted(steps, step, side="right") - 1
        return float(values[index]) if index >= 0 else None

    def first_smoothed_train_step(self, threshold: float, window: int = DEFAULT_TRAIN_WINDOW) -> int | None:
        """The first env step at which the smoothed training return is >= ``threshold``."""
        steps, values = self.smoothed_train(window)
        hits = np.nonzero(values >= threshold)[0]
        return int(steps[hits[0]]) if len(hits) else None

    def value_at(self, step: float) -> float | None:
        """The return at ``step``, linearly interpolated between evaluations; None outside them."""
        if step < self.steps[0] or step > self.steps[-1]:
            return None
        return float(np.interp(step, self.steps, self.returns))

    def first_step_reaching(self, threshold: float) -> int | None:
        """The first evaluation step whose return is >= ``threshold`` (None: never)."""
        hits = np.nonzero(self.returns >= threshold)[0]
        return int(self.steps[hits[0]]) if len(hits) else None


def _trailing_means(series: Sequence[tuple[float, float]], window: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps, means) of each run of ``window`` consecutive ``(step, value)`` rows, at the step of
    the last of them; full windows only."""
    if len(series) < window:
        return np.empty(0), np.empty(0)
    steps, values = np.asarray(series, dtype=float).T
    return steps[window - 1 :], np.convolve(values, np.ones(window) / window, mode="valid")


def _warn(message: str) -> None:
    print(f"cbdpi.plot: warning: {message}", file=sys.stderr)


def _is_ignored(override: str) -> bool:
    key = override.split("=", 1)[0].lstrip("+~")
    return any(key == ig or (ig.endswith((".", "/")) and key.startswith(ig)) for ig in IGNORED_OVERRIDES)


def run_label(algo: str, overrides: Iterable[str]) -> str:
    """``algo`` followed by the experiment-changing overrides, sorted: ``cbdpi loss.stabilize=false``."""
    return " ".join([algo, *sorted(_normalised(o) for o in overrides if not _is_ignored(o))])


def _normalised(override: str) -> str:
    # Hydra writes a multirun job's `x=false` as `x=False`: one setting, one label
    key, sep, value = override.partition("=")
    return f"{key}={value.lower()}" if sep and value in ("True", "False") else override


def _find_run_dirs(path: Path) -> list[Path]:
    if (path / "summary.json").is_file():
        return [path]
    found = {p.parent for p in path.rglob("summary.json")}
    # runs still in progress (or killed): no summary.json yet, but an eval CSV log
    found |= {p.parents[3] for p in path.rglob("scalars/eval/return.csv") if (p.parents[3] / "config.yaml").is_file()}
    return sorted(found)


def _csv_log(run_dir: Path, cfg, name: str) -> list[tuple[float, float]]:
    """``(step, value)`` rows of the CSV logger's ``scalars/<name>.csv`` ([] if absent)."""
    exp_name = OmegaConf.select(cfg, "logger.exp_name", default=None)
    candidates = [run_dir / exp_name / f"scalars/{name}.csv"] if exp_name else []
    candidates += sorted(run_dir.glob(f"*/scalars/{name}.csv"))
    for csv_path in candidates:
        if csv_path.is_file():
            with open(csv_path) as f:
                return [(float(row[0]), float(row[1])) for row in csv.reader(f) if len(row) >= 2]
    return []


def _time_limit(cfg) -> int | None:
    """The training env's episode limit in steps: ``env.max_episode_steps`` and, for a Gymnasium
    env, its registered limit, whichever ends an episode first (None: unknown)."""
    limits = [OmegaConf.select(cfg, "env.max_episode_steps", default=None)]
    name = OmegaConf.select(cfg, "env.name", default=None)
    if "gym" in str(OmegaConf.select(cfg, "env.constructor", default="")).lower() and name:
        try:
            import gymnasium

            limits.append(gymnasium.spec(name).max_episode_steps)
        except Exception:  # not registered here: the limit stays unknown
            pass
    limits = [int(limit) for limit in limits if limit]
    return min(limits) if limits else None


def _terminations(run_dir: Path, cfg, train_episodes) -> tuple[tuple[float, float], ...]:
    """Per training episode, whether the env ended it: train.py's ``train/episode_terminated``, or,
    for runs that did not log it, derived from the episodes' end steps: with one env and one frame
    per collected batch, consecutive end steps differ by an episode's length, and an episode
    shorter than the time limit was ended by the env."""
    logged = _csv_log(run_dir, cfg, "train/episode_terminated")
    if logged:
        return tuple(sorted(logged))
    one_by_one = all(
        OmegaConf.select(cfg, key, default=None) == 1
        for key in ("env.num_envs", "collector.frames_per_batch", "collector.num_collectors")
    )
    limit = _time_limit(cfg) if one_by_one and train_episodes else None
    if limit is None:
        return ()
    ends = [step for step, _ in train_episodes]
    lengths = np.diff([0.0, *ends])
    return tuple((end, float(length < limit)) for end, length in zip(ends, lengths, strict=True))


def _eval_returns(run_dir: Path, summary: dict, cfg) -> list[tuple[float, float]]:
    pairs = summary.get("eval_returns") or _csv_log(run_dir, cfg, "eval/return")  # CSV: unfinished run
    return [(float(s), float(r)) for s, r in pairs if r is not None and math.isfinite(float(r))]


def load_run(run_dir: str | Path) -> Run | None:
    """One run directory; None (with a warning line) when it has no evaluation return."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    if not config_path.is_file():
        config_path = run_dir / ".hydra" / "config.yaml"
    if not config_path.is_file():
        _warn(f"{run_dir}: no config.yaml, skipped")
        return None
    cfg = OmegaConf.load(config_path)
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    if summary.get("interrupted"):  # stopped, maybe resumed since: its CSV logs are the newer record
        summary = {}
    pairs = sorted(_eval_returns(run_dir, summary, cfg))
    if not pairs:
        _warn(f"{run_dir}: no evaluation returns, skipped")
        return None
    overrides_path = run_dir / ".hydra" / "overrides.yaml"
    overrides = (yaml.safe_load(overrides_path.read_text()) or []) if overrides_path.is_file() else []
    algo = OmegaConf.select(cfg, "algo", default=None) or "cbdpi"  # runs from before the algo switch
    steps, returns = zip(*pairs)
    train_episodes = tuple(sorted(_csv_log(run_dir, cfg, "train/episode_return")))
    return Run(
        path=run_dir,
        env=str(OmegaConf.select(cfg, "env.name", default="unknown")),
        label=run_label(str(algo), overrides),
        seed=OmegaConf.select(cfg, "seed", default=None),
        steps=np.asarray(steps, dtype=float),
        returns=np.asarray(returns, dtype=float),
        seconds=summary.get("seconds"),
        train_episodes=train_episodes,
        train_terminated=_terminations(run_dir, cfg, train_episodes),
        frames=summary.get("frames", max([steps[-1], *(step for step, _ in train_episodes[-1:])])),
    )


def load_runs(paths: Sequence[str | Path]) -> list[Run]:
    """Every run under ``paths`` (run directories or folders holding them, searched recursively).

    Raises ``NoRunsError`` when none has evaluation returns."""
    runs, seen = [], set()
    for path in map(Path, paths):
        if not path.exists():
            _warn(f"{path}: does not exist, skipped")
            continue
        for run_dir in _find_run_dirs(path):
            if run_dir.resolve() in seen:
                continue
            seen.add(run_dir.resolve())
            run = load_run(run_dir)
            if run is not None:
                runs.append(run)
    if not runs:
        raise NoRunsError(f"no run directory with evaluation returns found under {', '.join(map(str, paths))}")
    return runs


def group_runs(runs: Iterable[Run]) -> dict[tuple[str, str], list[Run]]:
    """Runs by (env, label), sorted by env, label and seed."""
    groups: dict[tuple[str, str], list[Run]] = {}
    for run in sorted(runs, key=lambda r: (r.env, r.label, r.seed if r.seed is not None else -1, str(r.path))):
        groups.setdefault((run.env, run.label), []).append(run)
    return groups


def mean_curve(runs: Sequence[Run], beyond: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Steps, mean and std over runs, on the union of their evaluation steps within the range all
    of them cover (linear interpolation between evaluations; exact where the steps are shared).

    ``beyond``: the continuation from there to the end of the longest run instead, over the runs
    that reach each step (None where no run goes further)."""
    return _mean_over([(r.steps, r.returns) for r in runs], beyond, stepwise=False)


def _mean_over(curves, beyond: bool, stepwise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    present = [(steps, values) for steps, values in curves if len(steps)]
    if not present:
        return None
    if len(present) < len(curves):
        # a run with no point yet (e.g. fewer training episodes than the window): no step has all
        # runs, so the whole curve is the continuation, over the runs that reach each step
        if not beyond:
            return None
        curves = present
        lo, hi = min(steps[0] for steps, _ in curves), max(steps[-1] for steps, _ in curves)
    else:
        lo, hi = max(steps[0] for steps, _ in curves), min(steps[-1] for steps, _ in curves)
        if beyond:
            lo, hi = hi, max(steps[-1] for steps, _ in curves)
            if hi <= lo:
                return None
    grid = np.unique(np.concatenate([steps for steps, _ in curves]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    rows = []
    for steps, values in curves:
        # step-wise: each run's last value at or before each step; else linear interpolation
        at = values[np.searchsorted(steps, grid, side="right") - 1] if stepwise else np.interp(grid, steps, values)
        rows.append(np.where((grid >= steps[0]) & (grid <= steps[-1]), at, np.nan))
    values = np.stack(rows)
    return grid, np.nanmean(values, 0), np.nanstd(values, 0)


def default_steps(runs: Sequence[Run], fractions: Sequence[float] = DEFAULT_FRACTIONS) -> list[int]:
    """The evaluation steps common to all ``runs`` nearest to ``fractions`` of the shortest run."""
    shortest = min(r.steps[-1] for r in runs)
    common = sorted(set.intersection(*(set(r.steps.tolist()) for r in runs)))
    common = [s for s in common if s <= shortest]
    if not common:
        return [int(round(f * shortest)) for f in fractions]
    picked = [min(common, key=lambda s, f=f: abs(s - f * shortest)) for f in fractions]
    return [int(s) for s in sorted(set(picked))]


def _fmt(x: float) -> str:
    return f"{x:.0f}" if float(x).is_integer() else f"{x:.1f}"


@dataclass
class Row:
    env: str
    label: str
    seeds: int
    at_steps: dict[int, tuple[float, float, int] | None]  # step -> (mean, std, seeds measured)
    threshold: float | None
    reached: list[int]  # per seed that reached the threshold: its first step doing so
    median_steps: float | None
    seconds: float | None  # mean wall time over the seeds that report one
    train_threshold: float | None = None
    train_reached: tuple[int, ...] = ()  # per seed reaching it: the step its first such episode ended
    # smoothed training return: step -> (mean, std, seeds measured) and, per crossing threshold,
    # the steps at which the seeds that crossed it first did
    train_at_steps: dict[int, tuple[float, float, int] | None] | None = None
    crossings: dict[float, tuple[int, ...]] | None = None
    # share of the smoothing window's training episodes ended by the env: step -> (mean, std, seeds)
    terminated_at_steps: dict[int, tuple[float, float, int] | None] | None = None


def _env_steps(
    runs: Sequence[Run], env: str, steps: Sequence[int] | dict[str | None, Sequence[int]] | None
) -> list[int]:
    """``env``'s step columns: ``steps`` for every env or per env (key None for the others), else
    ``default_steps`` of its runs."""
    per_env = steps if isinstance(steps, dict) else {None: steps}
    chosen = per_env.get(env) or per_env.get(None)
    return list(chosen) if chosen else default_steps([r for r in runs if r.env == env])


def summarize(
    runs: Sequence[Run],
    steps: Sequence[int] | dict[str | None, Sequence[int]] | None = None,
    thresholds: dict[str, float] | None = None,
    train_thresholds: dict[str, float] | None = None,
    train_crossings: dict[str, Sequence[float]] | None = None,
    train_window: int = DEFAULT_TRAIN_WINDOW,
) -> list[Row]:
    """The table's numbers, one ``Row`` per (env, label).

    ``steps``: the table's step columns, for every env or per env (``{env: steps}``, key None for
    the others); an env without any gets ``default_steps``. ``thresholds``: evaluation return per
    env for the steps-to-threshold column; ``train_thresholds``: training-episode return per env
    for the first-training-episode column (e.g. MountainCarContinuous-v0=0: the goal was reached).
    ``train_crossings``: per env, smoothed-training-return thresholds (``train_window`` episodes)
    whose first crossing step is reported; those envs also get the smoothed training return at the
    step columns.
    """
    thresholds = thresholds or {}
    train_thresholds = train_thresholds or {}
    train_crossings = train_crossings or {}
    rows = []
    for (env, label), group in group_runs(runs).items():
        env_steps = _env_steps(runs, env, steps)
        at_steps = {step: _cell(r.value_at(step) for r in group) for step in env_steps}
        threshold = thresholds.get(env)
        reached = []
        if threshold is not None:
            reached = [s for s in (r.first_step_reaching(threshold) for r in group) if s is not None]
        seconds = [r.seconds for r in group if r.seconds is not None]
        train_threshold = train_thresholds.get(env)
        train_reached = ()
        if train_threshold is not None:
            train_reached = tuple(
                s for s in (r.first_train_step_reaching(train_threshold) for r in group) if s is not None
            )
        train_at_steps = crossings = terminated_at_steps = None
        if env in train_crossings:
            train_at_steps = {step: _cell(r.smoothed_train_at(step, train_window) for r in group) for step in env_steps}
            if any(r.ended_early for r in runs if r.env == env):
                terminated_at_steps = {
                    step: _cell(r.terminated_share_at(step, train_window) for r in group) for step in env_steps
                }
            crossings = {
                value: tuple(
                    s for s in (r.first_smoothed_train_step(value, train_window) for r in group) if s is not None
                )
                for value in train_crossings[env]
            }
        rows.append(
            Row(
                env=env,
                label=label,
                seeds=len(group),
                at_steps=at_steps,
                threshold=threshold,
                reached=reached,
                median_steps=float(statistics.median(reached)) if reached else None,
                seconds=float(np.mean(seconds)) if seconds else None,
                train_threshold=train_threshold,
                train_reached=train_reached,
                train_at_steps=train_at_steps,
                crossings=crossings,
                terminated_at_steps=terminated_at_steps,
            )
        )
    return rows


def _cell(values: Iterable[float | None]) -> tuple[float, float, int] | None:
    """(mean, std, count) of the values that are not None; None if there are none."""
    values = [v for v in values if v is not None]
    return (float(np.mean(values)), float(np.std(values)), len(values)) if values else None


def _percent_cell(cell: tuple[float, float, int] | None, seeds: int) -> str:
    if cell is None:
        return "–"
    mean, std, n = cell
    return f"{100 * mean:.0f}% ± {100 * std:.0f}" + (f" ({n}/{seeds})" if n < seeds else "")


def _mean_cell(cell: tuple[float, float, int] | None, seeds: int) -> str:
    if cell is None:
        return "–"
    mean, std, n = cell
    return f"{mean:.1f} ± {std:.1f}" + (f" ({n}/{seeds})" if n < seeds else "")


def _median_cell(steps: Sequence[int], seeds: int) -> str:
    """``median (each seed's step, sorted; reached/seeds)``: with 3 seeds a median alone hides the spread."""
    median = "–" if not steps else f"{statistics.median(steps):.0f}"  # an env step: no half steps
    each = f"{', '.join(str(s) for s in sorted(steps))}; " if len(steps) > 1 else ""
    return f"{median} ({each}{len(steps)}/{seeds})"


def format_table(rows: Sequence[Row], train_window: int = DEFAULT_TRAIN_WINDOW) -> str:
    """Markdown: one section and table per env."""
    lines = [
        "Deterministic evaluation return: mean ± std over seeds (ddof=0), linearly interpolated between "
        "evaluations; (k/n): only k of the n seeds reached that step. Steps to threshold: median over the "
        "seeds that reached it (their steps, sorted; reached/seeds). First training episode ≥ X: median "
        "env step at which the first training episode with that return ended, over the seeds that had one "
        "(their steps, sorted; had one/seeds). "
        f"Training return (where shown): the mean of {train_window} consecutive training episodes, at the "
        "step the last of them ended; 'train ≥ X': median first step at which it is ≥ X (the crossing "
        "seeds' steps, sorted; crossed/seeds).",
    ]
    if any(row.terminated_at_steps is not None for row in rows):
        lines[0] += (
            " 'Ended early': the share of those episodes the env ended before its time limit (a fall, a crash, a goal)."
        )
    for env in sorted({row.env for row in rows}):
        env_rows = [row for row in rows if row.env == env]
        steps = sorted({s for row in env_rows for s in row.at_steps})
        threshold = env_rows[0].threshold
        header = ["label", "seeds", *[f"eval @ {s}" for s in steps]]
        crossing_values = sorted({v for row in env_rows for v in (row.crossings or {})})
        with_train = any(row.train_at_steps is not None for row in env_rows)
        with_terminated = any(row.terminated_at_steps is not None for row in env_rows)
        if with_train:
            header += [f"train @ {s}" for s in steps]
            header += [f"ended early @ {s}" for s in steps] if with_terminated else []
            header += [f"train ≥ {_fmt(v)}" for v in crossing_values]
        if threshold is not None:
            header.append(f"steps to ≥ {_fmt(threshold)}")
        train_threshold = env_rows[0].train_threshold
        if train_threshold is not None:
            header.append(f"first training episode ≥ {_fmt(train_threshold)}")
        header.append("wall time (s)")
        lines += ["", f"## {env}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in env_rows:
            cells = [row.label, str(row.seeds)]
            cells += [_mean_cell(row.at_steps.get(step), row.seeds) for step in steps]
            if with_train:
                train_at = row.train_at_steps or {}
                cells += [_mean_cell(train_at.get(step), row.seeds) for step in steps]
                if with_terminated:
                    terminated_at = row.terminated_at_steps or {}
                    cells += [_percent_cell(terminated_at.get(step), row.seeds) for step in steps]
                cells += [_median_cell((row.crossings or {}).get(v, ()), row.seeds) for v in crossing_values]
            if threshold is not None:
                cells.append(_median_cell(row.reached, row.seeds))
            if train_threshold is not None:
                cells.append(_median_cell(row.train_reached, row.seeds))
            cells.append(_or_dash(row.seconds))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_seed_table(
    runs: Sequence[Run],
    steps: Sequence[int] | dict[str | None, Sequence[int]] | None = None,
    train_crossings: dict[str, Sequence[float]] | None = None,
    train_window: int = DEFAULT_TRAIN_WINDOW,
    thresholds: dict[str, float] | None = None,
    train_thresholds: dict[str, float] | None = None,
) -> str:
    """Markdown: per env, one row per run, the numbers a mean over seeds hides.

    Evaluation return at the step columns, the last smoothed training return (and the step its
    window ended), each crossing step of ``train_crossings``, the steps of ``thresholds`` and
    ``train_thresholds`` as in ``format_table``, and how many training episodes the env ended
    before its time limit: all, and those ending after the first step column (past the warm-up
    and the first falls, where "stopped falling" shows)."""
    train_crossings, thresholds, train_thresholds = train_crossings or {}, thresholds or {}, train_thresholds or {}
    groups = group_runs(runs)
    lines = []
    for env in sorted({run.env for run in runs}):
        env_runs = [run for (group_env, _), group in groups.items() if group_env == env for run in group]
        env_steps = sorted(set(_env_steps(runs, env, steps)))
        crossings = sorted(train_crossings.get(env, ()))
        threshold, train_threshold = thresholds.get(env), train_thresholds.get(env)
        ended = any(run.ended_early for run in env_runs)
        header = ["label", "seed", "frames", "eval @ " + " / ".join(map(str, env_steps))]
        header.append(f"training return (last {train_window} episodes, at step)")
        header += [f"train ≥ {_fmt(value)}" for value in crossings]
        header += [] if threshold is None else [f"steps to ≥ {_fmt(threshold)}"]
        header += [] if train_threshold is None else [f"first training episode ≥ {_fmt(train_threshold)}"]
        header += [f"training episodes ended early: all / after {env_steps[0]}"] if ended else []
        header.append("wall time (s)")
        lines += ["", f"## {env}, per seed", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for run in env_runs:
            train_steps, train_values = run.smoothed_train(train_window)
            cells = [run.label, _or_dash(run.seed), _or_dash(run.frames)]
            cells.append(" / ".join(_or_dash(run.value_at(step)) for step in env_steps))
            cells.append(f"{train_values[-1]:.1f} ({train_steps[-1]:.0f})" if len(train_steps) else "–")
            cells += [_or_dash(run.first_smoothed_train_step(value, train_window)) for value in crossings]
            if threshold is not None:
                cells.append(_or_dash(run.first_step_reaching(threshold)))
            if train_threshold is not None:
                cells.append(_or_dash(run.first_train_step_reaching(train_threshold)))
            if ended and not run.train_terminated:  # neither logged nor derivable for this run
                cells.append("–")
            elif ended:
                after = [e for step, e in run.train_terminated if step > env_steps[0]]
                total = sum(e for _, e in run.train_terminated)
                cells.append(f"{total:.0f} of {len(run.train_terminated)} / {sum(after):.0f} of {len(after)}")
            cells.append(_or_dash(run.seconds))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _or_dash(value: float | None) -> str:
    return "–" if value is None else f"{value:.0f}"


def write_table(
    runs: Sequence[Run],
    path: str | Path | None = None,
    steps: Sequence[int] | dict[str | None, Sequence[int]] | None = None,
    thresholds: dict[str, float] | None = None,
    train_thresholds: dict[str, float] | None = None,
    train_crossings: dict[str, Sequence[float]] | None = None,
    train_window: int = DEFAULT_TRAIN_WINDOW,
    per_seed: bool = False,
) -> str:
    """The markdown table of ``summarize`` (and, ``per_seed``, ``format_seed_table``'s after it);
    written to ``path`` if given. Returns the markdown."""
    rows = summarize(runs, steps, thresholds, train_thresholds, train_crossings, train_window)
    table = format_table(rows, train_window)
    if per_seed:
        table += format_seed_table(runs, steps, train_crossings, train_window, thresholds, train_thresholds)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(table)
    return table


def _band(ax, curve, continuation, label: str, color: str) -> None:
    """A mean line with its ± std band; ``continuation`` (the same over fewer seeds) dashed; either
    may be None. One ``color`` per label in every panel, so one legend serves them all."""
    if curve is not None:
        steps, mean, std = curve
        ax.plot(steps, mean, label=label, color=color, marker="o" if len(steps) < 2 else None)
        ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
    if continuation is not None:
        steps, mean, std = continuation
        ax.plot(steps, mean, color=color, linestyle="--", linewidth=1, marker="o" if len(steps) < 2 else None)
        ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.1, linewidth=0)


def mean_train_curve(
    runs: Sequence[Run], window: int, beyond: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Steps, mean and std over runs of the smoothed training return (step-wise: each run's last
    full window at each step), on the union of their episode-end steps they all cover; ``beyond``
    as for ``mean_curve``."""
    return _mean_over([r.smoothed_train(window) for r in runs], beyond, stepwise=True)


def mean_terminated_curve(
    runs: Sequence[Run], window: int, beyond: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``mean_train_curve`` of the share of training episodes the env ended before its time limit."""
    return _mean_over([_trailing_means(r.train_terminated, window) for r in runs], beyond, stepwise=True)


def figure_panels(runs: Sequence[Run]) -> dict[str, list[str]]:
    """The panels of each env's column: ``eval`` always, ``train`` where training episodes were
    logged, ``ended early`` where one of them ended before the time limit (the table's rule; a
    label gets a curve there when all its runs know how their episodes ended, ``_mean_over``)."""
    with_train = any(run.train_episodes for run in runs)
    panels = {}
    for env in sorted({run.env for run in runs}):
        ended_early = with_train and any(run.ended_early for run in runs if run.env == env)
        panels[env] = ["eval"] + ["train"] * with_train + ["ended early"] * ended_early
    return panels


def plot_curves(
    runs: Sequence[Run],
    path: str | Path,
    thresholds: dict[str, float] | None = None,
    train_window: int = DEFAULT_TRAIN_WINDOW,
) -> Path:
    """``curves_figure`` saved as a PNG at ``path``; the path."""
    fig = curves_figure(runs, thresholds, train_window)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def curves_figure(
    runs: Sequence[Run], thresholds: dict[str, float] | None = None, train_window: int = DEFAULT_TRAIN_WINDOW
):
    """One column per env, one line per label (mean ± std band over seeds; dashed where a label's
    longer runs go on without the shorter ones): the deterministic evaluation return on top;
    where training episodes were logged, the smoothed training return below it; for envs where a
    training episode ended early, the share of those episodes the env ended before its time limit."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    thresholds = thresholds or {}
    groups = group_runs(runs)
    envs = sorted({env for env, _ in groups})
    panels_of = figure_panels(runs)
    with_train = any("train" in panels for panels in panels_of.values())
    terminated_envs = {env for env, panels in panels_of.items() if "ended early" in panels}
    with_terminated = bool(terminated_envs)
    rows = 1 + with_train + with_terminated
    fig = Figure(figsize=(6 * len(envs), 4.5 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, len(envs), squeeze=False)
    for column, env in enumerate(envs):
        eval_ax = axes[0][column]
        env_groups = [(label, group) for (group_env, label), group in groups.items() if group_env == env]
        for index, (label, group) in enumerate(env_groups):
            curves = [(0, mean_curve(group), mean_curve(group, beyond=True))]
            for row, shown, curve_of in [
                (1, with_train, mean_train_curve),
                (2, env in terminated_envs, mean_terminated_curve),
            ]:
                if shown:
                    curves.append((row, curve_of(group, train_window), curve_of(group, train_window, beyond=True)))
            partial = any(beyond is not None for _, _, beyond in curves)
            name = textwrap.fill(f"{label} (n={len(group)}" + ("; dashed: fewer seeds" if partial else "") + ")", 60)
            for row, curve, beyond in curves:
                _band(axes[row][column], curve, beyond, name, f"C{index % 10}")
        if env in thresholds:
            eval_ax.axhline(thresholds[env], color="grey", linestyle="--", linewidth=1)
        eval_ax.set_title(env)
        eval_ax.set_ylabel("deterministic eval return")
        panels = [eval_ax]
        if with_train:
            axes[1][column].set_ylabel(f"training return ({train_window}-episode mean)")
            panels.append(axes[1][column])
        if with_terminated and env not in terminated_envs:
            axes[2][column].set_visible(False)
        elif with_terminated:
            axes[2][column].set_ylabel(f"share ended before the time limit\n({train_window}-episode mean)")
            axes[2][column].set_ylim(-0.05, 1.05)
            panels.append(axes[2][column])
        for ax in panels:
            ax.set_xlabel("env steps")
            ax.grid(alpha=0.3)
        # below the column, with the evaluation panel's lines: every label has one there (a run
        # without evaluations is not loaded), and the colours are the same in every panel
        handles, labels = eval_ax.get_legend_handles_labels()
        panels[-1].legend(handles, labels, fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.15))
    return fig


def parse_thresholds(values: Iterable[str], option: str = "--threshold") -> dict[str, float]:
    """``["Pendulum-v1=-200,MountainCarContinuous-v0=90"]`` -> ``{env: threshold}``."""
    thresholds = {}
    for value in values:
        for item in filter(None, value.split(",")):
            env, sep, number = item.rpartition("=")
            try:
                if not sep or not env:
                    raise ValueError
                thresholds[env] = float(number)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{option} {item!r}: expected ENV=NUMBER") from None
    return thresholds


def parse_crossings(values: Iterable[str]) -> dict[str, list[float]]:
    """``["Env=-100,Env=0", "Env=100"]`` -> ``{"Env": [-100.0, 0.0, 100.0]}``."""
    crossings: dict[str, list[float]] = {}
    for value in values:
        for item in filter(None, value.split(",")):
            for env, number in parse_thresholds([item], "--train-crossing").items():
                crossings.setdefault(env, []).append(number)
    return crossings


def _parse_steps(value: str) -> tuple[str | None, list[int]]:
    """``5000,10000`` (every env) or ``ENV=5000,10000`` -> ``(env or None, steps)``."""
    env, sep, numbers = value.rpartition("=")
    try:
        return (env if sep else None), [int(float(s)) for s in numbers.split(",") if s]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--steps {value!r}: expected comma-separated step counts, optionally after ENV="
        ) from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cbdpi.plot", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories, or folders searched recursively for them")
    parser.add_argument("--out", default="docs/curves.png", help="the figure (PNG)")
    parser.add_argument("--table", default=None, help="also write the markdown table there (it is printed anyway)")
    parser.add_argument(
        "--threshold", action="append", default=[], help="ENV=RETURN[,ENV=RETURN...] for the steps-to-threshold column"
    )
    parser.add_argument(
        "--train-threshold",
        action="append",
        default=[],
        help="ENV=RETURN[,...]: a column with the first training episode reaching RETURN",
    )
    parser.add_argument(
        "--train-crossing",
        action="append",
        default=[],
        help="ENV=RETURN[,ENV=RETURN...]: columns with the first step the smoothed training return is >= RETURN "
        "(repeatable, several per env)",
    )
    parser.add_argument(
        "--per-seed", action="store_true", help="also a table with one row per run (each seed's numbers)"
    )
    parser.add_argument(
        "--train-window", type=int, default=DEFAULT_TRAIN_WINDOW, help="episodes per smoothed training return"
    )
    parser.add_argument(
        "--steps",
        type=_parse_steps,
        action="append",
        default=[],
        help="env steps of the table's columns, comma-separated; ENV=... for one env (repeatable)",
    )
    args = parser.parse_args(argv)
    try:
        thresholds = parse_thresholds(args.threshold)
        train_thresholds = parse_thresholds(args.train_threshold, "--train-threshold")
        train_crossings = parse_crossings(args.train_crossing)
    except argparse.ArgumentTypeError as err:
        parser.error(str(err))
    if args.train_window < 1:
        parser.error(f"--train-window {args.train_window}: must be >= 1 episode")
    steps = dict(args.steps) or None
    try:
        runs = load_runs(args.runs)
    except NoRunsError as err:
        print(f"cbdpi.plot: error: {err}", file=sys.stderr)
        return 2
    table = write_table(
        runs, args.table, steps, thresholds, train_thresholds, train_crossings, args.train_window, args.per_seed
    )
    plot_curves(runs, args.out, thresholds, args.train_window)
    print(table, end="")
    print(f"cbdpi.plot: {len(runs)} runs; wrote {args.out}" + (f" and {args.table}" if args.table else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
