"""Algorithms compared across seeds with the field's statistics: rliable's interquartile mean
(IQM) and stratified-bootstrap 95% confidence intervals (Agarwal et al., NeurIPS 2021), the
probability of improvement, and the paper's own views (training return per episode, falls).

    python -m cbdpi.analysis RUN_DIRS... --out docs/peers --steps BipedalWalker-v3=25000,50000,100000 \\
        --steps Pendulum-v1=5000,10000,20000 --reference cbdpi

Each argument is a run directory or a folder holding them (``cbdpi.run_logs``: finished, stopped
or in-flight runs, or the CSV logs under ``docs/runs/``). Runs group by env and label (``algo``
plus the overrides that change the experiment). Writes, per env, ``<out>_<env>.png`` (IQM
evaluation return against env steps with its 95% band; training return per episode and per env
step; training episodes ended by a fall, cumulated, where any did) and one markdown file ``<out>.md`` with, per
env:

- IQM [95% CI] of the evaluation return at each ``--steps``, wall time per 100k env steps,
  gradient steps per env step, the commits the runs ran, published numbers where known (labelled
  so), and for each ``--reference`` label, against each other label on the seeds both have
  (a seed fixes the evaluation's start states): the probability that it improves on it, and
  the mean difference of their returns seed by seed;
- the training episodes: IQM of the smoothed training return at the same steps, the first step
  it crosses each ``--train-crossing``, the first evaluation at ``--threshold``, the falls;
- one row per run.

With few seeds an IQM is a trimmed mean: 3 seeds trim none (it is their mean), 5 trim one from
each end. A run scores at a step only if it was evaluated there (``Run.value_at`` between its
evaluations): a label's cell names how many seeds it holds.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from cbdpi.run_logs import (
    DEFAULT_TRAIN_WINDOW,
    NoRunsError,
    Run,
    load_runs,
    parse_crossings,
    parse_names,
    parse_steps,
    parse_thresholds,
)

REPS = 2000  # bootstrap resamples (rliable's examples use 2000-50000; 2000 keeps a table under a second)
SMOOTH = DEFAULT_TRAIN_WINDOW  # training episodes per trailing mean
# the smoothed training return's landmarks: "stops being very bad" (-100: no longer falling at
# once), 0, "walks" (100); and the evaluation return that counts as solved
TRAIN_CROSSINGS = {"BipedalWalker-v3": (-100.0, 0.0, 100.0)}
THRESHOLDS = {"Pendulum-v1": -200.0}

# Published numbers, not measured here: rl-baselines3-zoo's trained agents (one seed each,
# deterministic evaluation of 10 episodes; DLR-RM/rl-trained-agents */BipedalWalker-v3_1/
# evaluations.npz) and its benchmark table (final scores at 500k).
PUBLISHED = {
    "BipedalWalker-v3": {
        "tqc (zoo agent)": {50_000: 239.5, 100_000: 324.9, 300_000: 332.3, 500_000: 293.4},
        "sac (zoo agent)": {50_000: -48.1, 100_000: -72.7, 300_000: 194.4, 500_000: 297.2},
        "td3 (zoo agent)": {50_000: -103.2, 100_000: -11.8, 300_000: 314.8, 500_000: 310.8},
    }
}
PUBLISHED_FINAL = "rl-baselines3-zoo benchmark at 500k steps: SAC 297.7 ± 33.1, TQC 329.8"


def _rliable():
    # imported on use: rliable pulls in arch/statsmodels (a second of import), which train.py never needs
    from rliable import library as rly
    from rliable import metrics

    return rly, metrics


def run_table(runs: Sequence[Run], commits: dict[str, str] | None = None) -> pd.DataFrame:
    """One row per run: env, label, seed, frames reached, seconds, updates, commit (``commits``:
    label -> commit, for runs whose logs do not record it)."""
    rows = []
    for run in runs:
        rows.append(
            {
                "env": run.env,
                "label": run.label,
                "seed": run.seed,
                "frames": run.frames,
                "seconds": run.seconds,
                "updates": run.updates,
                "critic_steps": None if run.updates is None else run.updates * run.critic_steps_per_update,
                "commit": run.commit or (commits or {}).get(run.label),
                "path": str(run.path),
            }
        )
    return pd.DataFrame(rows)


def episode_table(runs: Sequence[Run]) -> pd.DataFrame:
    """One row per training episode: env, label, seed, episode index, env step it ended at,
    return, and whether the env ended it (a fall) where known."""
    frames = []
    for run in runs:
        if not run.train_episodes:
            continue
        steps, returns = map(np.asarray, zip(*run.train_episodes))
        # how each episode ended, by end step; one batch can end several episodes at one step
        ended = defaultdict(list)
        for step, fell in run.train_terminated:
            ended[step].append(fell)
        frames.append(
            pd.DataFrame(
                {
                    "env": run.env,
                    "label": run.label,
                    "seed": run.seed,
                    "episode": np.arange(1, len(steps) + 1),
                    "step": steps,
                    "return": returns,
                    "fell": [ended[step].pop(0) if ended[step] else np.nan for step in steps],
                }
            )
        )
    columns = ["env", "label", "seed", "episode", "step", "return", "fell"]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)


def scores_at(runs: Sequence[Run], step: float) -> np.ndarray:
    """(runs with a score at ``step``, 1 task) evaluation returns, rliable's layout."""
    values = [v for v in (run.value_at(step) for run in runs) if v is not None]
    return np.asarray(values, dtype=float).reshape(-1, 1)


def _bootstrap(scores, statistic, reps: int, seed: int) -> tuple[float, float, float]:
    """``statistic`` of ``scores`` (runs x tasks, or a tuple of such for a two-sample statistic)
    and its stratified-bootstrap 95% interval, rliable's."""
    rly, _ = _rliable()
    np.random.seed(seed)  # rliable draws from numpy's global generator: the same table every time
    point, interval = rly.get_interval_estimates({"s": scores}, statistic, reps=reps)
    low, high = np.ravel(interval["s"])
    return float(np.ravel(point["s"])[0]), float(low), float(high)


def iqm_interval(scores: np.ndarray, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """IQM of ``scores`` (runs x tasks) and its stratified-bootstrap 95% interval."""
    metrics = _rliable()[1]
    return _bootstrap(scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps, seed)


def iqm_curve(runs: Sequence[Run], steps: np.ndarray, reps: int = REPS) -> pd.DataFrame:
    """IQM and 95% interval at each of ``steps`` where at least 2 runs have a score."""
    rows = []
    for step in steps:
        scores = scores_at(runs, step)
        if len(scores) >= 2:
            iqm, low, high = iqm_interval(scores, reps)
            rows.append({"step": step, "iqm": iqm, "low": low, "high": high, "seeds": len(scores)})
    return pd.DataFrame(rows, columns=["step", "iqm", "low", "high", "seeds"])


def paired_scores(x_runs: Sequence[Run], y_runs: Sequence[Run], step: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The scores at ``step`` of the seeds both groups have, row i of each the same seed (two
    empty arrays where they share none); None where a run's seed is unknown or a group has a seed
    twice, so that seeds cannot pair. A run's seed fixes its evaluation's start states
    (``cbdpi.evaluation``), which on Pendulum-v1 move a converged policy's return far more than
    the algorithm does (docs/implementation.md), so runs of one seed compare like with like."""

    def by_seed(runs: Sequence[Run]) -> dict[int, float] | None:
        scored = [(run.seed, run.value_at(step)) for run in runs]
        scored = [(s, v) for s, v in scored if v is not None]
        seeds = [s for s, _ in scored]
        return None if None in seeds or len(set(seeds)) < len(seeds) else dict(scored)

    x, y = by_seed(x_runs), by_seed(y_runs)
    if x is None or y is None:
        return None
    common = sorted(x.keys() & y.keys())
    return (
        np.asarray([x[s] for s in common], dtype=float).reshape(-1, 1),
        np.asarray([y[s] for s in common], dtype=float).reshape(-1, 1),
    )


def paired_difference(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """Mean of ``x - y`` over paired seeds (rows), with its percentile-bootstrap 95% interval over
    the seeds (rliable's bootstrap; with few seeds it covers less than 95%)."""
    return _bootstrap(x - y, lambda d: np.array([d.mean()]), reps, seed)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0):
    """P(a run of X scores above a run of Y), with its stratified-bootstrap 95% interval."""
    return _bootstrap((x, y), _rliable()[1].probability_of_improvement, reps, seed)


def group(runs: Sequence[Run]) -> dict[str, dict[str, list[Run]]]:
    """env -> label -> runs, labels in order of first appearance."""
    grouped: dict[str, dict[str, list[Run]]] = {}
    for run in runs:
        grouped.setdefault(run.env, {}).setdefault(run.label, []).append(run)
    return grouped


def _cell(runs: Sequence[Run], step: float) -> str:
    return _iqm_cell([run.value_at(step) for run in runs])


def _iqm_cell(values: Sequence[float | None]) -> str:
    """``IQM [low, high] (seeds)`` of the values that are not None."""
    scores = np.asarray([v for v in values if v is not None], dtype=float).reshape(-1, 1)
    if len(scores) == 0:
        return "–"
    if len(scores) == 1:
        return f"{scores[0, 0]:.0f} (1 seed)"
    iqm, low, high = iqm_interval(scores)
    return f"{iqm:.0f} [{low:.0f}, {high:.0f}] ({len(scores)})"


def _steps_cell(steps: Sequence[int | None]) -> str:
    """``median (each seed's step; reached/seeds)``: with 3-5 seeds a median alone hides the spread."""
    reached = sorted(s for s in steps if s is not None)
    median = f"{np.median(reached):.0f}" if reached else "–"
    each = f"{', '.join(map(str, reached))}; " if len(reached) > 1 else ""
    return f"{median} ({each}{len(reached)}/{len(steps)})"


def _with_falls(labels: dict[str, list[Run]]) -> bool:
    """Whether any training episode of the env ended early (never, e.g., on Pendulum): its tables'
    falls columns."""
    return any(run.ended_early for runs in labels.values() for run in runs)


def _falls_after(runs: Sequence[Run], step: float) -> str:
    """Training episodes ended by a fall after ``step``, of all that ended then, over the runs
    that know how their episodes ended."""
    known = [run for run in runs if run.train_terminated]
    if not known:
        return "–"
    ended = [fell for run in known for end, fell in run.train_terminated if end > step]
    return f"{sum(ended):.0f} of {len(ended)}" + (
        f" ({len(known)}/{len(runs)} seeds)" if len(known) < len(runs) else ""
    )


def _hours_per_100k(table: pd.DataFrame) -> str:
    done = table.dropna(subset=["seconds", "frames"])
    if done.empty:
        return "–"
    hours = done["seconds"] / done["frames"] * 1e5 / 3600
    return f"{hours.median():.1f}"


def _grad_steps(table: pd.DataFrame) -> str:
    done = table.dropna(subset=["critic_steps", "frames"])
    return "–" if done.empty else f"{(done['critic_steps'] / done['frames']).median():.2f}"


def format_tables(
    runs: Sequence[Run],
    steps: dict[str | None, list[int]],
    references: Sequence[str] = (),
    commits: dict | None = None,
    crossings: dict[str, Sequence[float]] | None = None,
    thresholds: dict[str, float] | None = None,
    window: int = SMOOTH,
) -> str:
    """The markdown tables of every env (see the module docstring)."""
    crossings = TRAIN_CROSSINGS if crossings is None else crossings
    thresholds = THRESHOLDS if thresholds is None else thresholds
    runs_df = run_table(runs, commits)
    out = []
    for env, labels in group(runs).items():
        env_runs = [run for group_runs in labels.values() for run in group_runs]
        env_steps = steps.get(env) or steps.get(None) or sorted({int(s) for r in env_runs for s in r.steps[-1:]})
        out.append(f"## {env}\n")
        header = ["label", "seeds", *map(_k, env_steps), "h / 100k steps", "critic gradient steps / env step"]
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "---|" * len(header))
        for label, group_runs in labels.items():
            table = runs_df[(runs_df.env == env) & (runs_df.label == label)]
            ran = ", ".join(sorted({c for c in table.commit if c})) or "?"
            cells = [_cell(group_runs, s) for s in env_steps]
            row = [f"{label} (`{ran}`)", str(len(group_runs)), *cells, _hours_per_100k(table), _grad_steps(table)]
            out.append("| " + " | ".join(row) + " |")
        for label, values in PUBLISHED.get(env, {}).items():
            cells = [f"{values[s]:.0f}" if s in values else "–" for s in env_steps]
            out.append("| " + " | ".join([f"{label}: published, not measured here", "1", *cells, "–", "–"]) + " |")
        if PUBLISHED.get(env):
            out.append(f"\n{PUBLISHED_FINAL} (published, not measured here).")
        out.append(
            "\nCells: IQM of the evaluation return [stratified-bootstrap 95% CI] (seeds scored at that step); "
            "h / 100k steps: median wall time per 100k env steps of the finished runs, one thread each; "
            "critic gradient steps: of each critic (a peer's update is one gradient step of each network, "
            "CBDPI's a pass of Algorithm 1, `schedule.critic_gradient_steps` of each critic)."
        )
        for reference in references:
            if reference in labels:
                out.append(_improvement_table(labels, reference, env_steps))
        out.append(_training_table(labels, env_steps, crossings.get(env, ()), thresholds.get(env), window))
        out.append(_seed_table(labels, runs_df, env_steps, crossings.get(env, ()), window))
        out.append("")
    return "\n".join(out) + "\n"


def _training_table(
    labels: dict[str, list[Run]], env_steps: list[int], crossings: Sequence[float], threshold: float | None, window: int
) -> str:
    """The paper's view: the training return (the mean of ``window`` consecutive episodes, at the
    step the last of them ended), the first step it crosses each of ``crossings``, the first
    evaluation at ``threshold`` or better, and the falls after the first step column."""
    if not any(run.train_episodes for runs in labels.values() for run in runs):
        return ""
    falls = _with_falls(labels)
    header = ["label", *(f"train @ {_k(s)}" for s in env_steps), *(f"train ≥ {v:g}" for v in crossings)]
    header += [] if threshold is None else [f"eval ≥ {threshold:g}"]
    header += [f"falls after {_k(env_steps[0])}"] if falls else []
    lines = [
        "\nTraining episodes: "
        + "; ".join(
            [
                f"the return of {window} consecutive training episodes, IQM [95% CI] (seeds)",
                "train ≥ X: the first env step at which it is ≥ X, the median over the seeds that crossed (each one's step; crossed/seeds)",
                *(
                    []
                    if threshold is None
                    else [f"eval ≥ {threshold:g}: the first evaluation step at that return or better"]
                ),
                *(
                    [
                        "falls: training episodes the env ended before its time limit, of all that ended, summed over seeds"
                    ]
                    if falls
                    else []
                ),
            ]
        )
        + ".\n",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for label, runs in labels.items():
        cells = [_iqm_cell([run.smoothed_train_at(s, window) for run in runs]) for s in env_steps]
        cells += [_steps_cell([run.first_smoothed_train_step(v, window) for run in runs]) for v in crossings]
        if threshold is not None:
            cells.append(_steps_cell([run.first_step_reaching(threshold) for run in runs]))
        cells += [_falls_after(runs, env_steps[0])] if falls else []
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _seed_table(
    labels: dict[str, list[Run]], runs_df: pd.DataFrame, env_steps: list[int], crossings: Sequence[float], window: int
) -> str:
    """One row per run: the numbers an IQM over a few seeds hides."""
    header = ["label", "seed", "commit", "frames", "eval @ " + " / ".join(map(_k, env_steps))]
    falls = _with_falls(labels)
    header += [f"train (last {window} episodes, at step)", *(f"train ≥ {v:g}" for v in crossings)]
    header += ["falls", "hours"] if falls else ["hours"]
    lines = ["\nPer seed:\n", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, runs in labels.items():
        for run in sorted(runs, key=lambda r: (r.seed is None, r.seed)):
            row = runs_df[runs_df.path == str(run.path)].iloc[0]
            train_steps, train_values = run.smoothed_train(window)
            cells = [label, _or_dash(run.seed), row.commit or "?", _or_dash(run.frames)]
            cells.append(" / ".join(_or_dash(run.value_at(s)) for s in env_steps))
            cells.append(f"{train_values[-1]:.0f} ({train_steps[-1]:.0f})" if len(train_steps) else "–")
            cells += [_or_dash(run.first_smoothed_train_step(v, window)) for v in crossings]
            fell = [f for _, f in run.train_terminated]
            cells += [f"{sum(fell):.0f} of {len(fell)}" if fell else "–"] if falls else []
            cells.append("–" if pd.isna(row.seconds) else f"{row.seconds / 3600:.2f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _k(step: float) -> str:
    return f"{step / 1000:g}k"


def _or_dash(value: float | None) -> str:
    return "–" if value is None or pd.isna(value) else f"{value:.0f}"


# fewer paired seeds than this: the paired difference's mean alone (a bootstrap over 2 seeds
# spans their two differences, not a 95% interval)
MIN_PAIRED_SEEDS_FOR_INTERVAL = 3


def _improvement_table(labels: dict[str, list[Run]], reference: str, env_steps: list[int]) -> str:
    """P(reference > label) on the seeds both have, and the mean paired difference of their
    returns; where seeds cannot pair (``paired_scores`` None), P over every run, marked unpaired."""
    p_rows, d_rows, scored = [], [], False
    for label, other in labels.items():
        if label == reference:
            continue
        p_cells, d_cells = [], []
        for step in env_steps:
            pairs = paired_scores(labels[reference], other, step)
            x, y = pairs or (scores_at(labels[reference], step), scores_at(other, step))
            if len(x) < 2 or len(y) < 2:
                p_cells.append("–")
                d_cells.append("–")
                continue
            scored = True
            p, low, high = probability_of_improvement(x, y)
            compared = f"({len(x)})" if pairs else f"({len(x)} vs {len(y)} runs, unpaired)"
            p_cells.append(f"{p:.2f} [{low:.2f}, {high:.2f}] {compared}")
            if pairs is None:
                d_cells.append("–")
            elif len(x) < MIN_PAIRED_SEEDS_FOR_INTERVAL:
                d_cells.append(f"{np.mean(x - y):+.0f} ({len(x)})")
            else:
                d, low, high = paired_difference(x, y)
                d_cells.append(f"{d:+.0f} [{low:+.0f}, {high:+.0f}] ({len(x)})")
        p_rows.append(f"| {label} | " + " | ".join(p_cells) + " |")
        d_rows.append(f"| {label} | " + " | ".join(d_cells) + " |")
    if not scored:
        return f"\nP({reference} > label): not given, no step has 2 seeds of {reference} that another label has too."
    header = ["| label | " + " | ".join(map(_k, env_steps)) + " |", "|" + "---|" * (len(env_steps) + 1)]
    lines = [
        f"\nP({reference} > label): probability that a run of {reference} scores above a run of the other label",
        "at the step [95% CI] (seeds), on the seeds both have (a seed fixes the evaluation's start states; it",
        "still compares runs of different seeds, the difference below does not); 0.5 = no difference.\n",
        *header,
        *p_rows,
        f"\n{reference} − label, seed by seed: the mean difference of the evaluation return on the same seeds",
        f"[percentile-bootstrap 95% CI over the seeds, from {MIN_PAIRED_SEEDS_FOR_INTERVAL} seeds; with 5 or fewer",
        "it covers less] (seeds); 0 = no difference.\n",
        *header,
        *d_rows,
    ]
    return "\n".join(lines)


def _smoothed(values: np.ndarray, window: int = SMOOTH) -> np.ndarray:
    return pd.Series(values).rolling(window, min_periods=window).mean().to_numpy()


def plot_env(env: str, labels: dict[str, list[Run]], episodes: pd.DataFrame, path: Path, window: int = SMOOTH) -> None:
    """``env_figure`` saved as a PNG at ``path``."""
    fig = env_figure(env, labels, episodes, window=window)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def env_figure(env: str, labels: dict[str, list[Run]], episodes: pd.DataFrame, reps: int = 500, window: int = SMOOTH):
    """The panels of one env (module docstring), as a matplotlib ``Figure``: the falls' panel only
    where a training episode ended early (never on Pendulum-v1)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    falls = _with_falls(labels)
    fig = Figure(figsize=(22 if falls else 16.5, 4.8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 4 if falls else 3)
    colors = [f"C{i}" for i in range(10)]
    for index, (label, group_runs) in enumerate(labels.items()):
        color = colors[index % len(colors)]
        grid = np.unique(np.concatenate([run.steps for run in group_runs]))
        curve = iqm_curve(group_runs, grid, reps=reps)
        if len(curve):
            axes[0].plot(curve.step, curve.iqm, color=color, label=f"{label} ({len(group_runs)})")
            axes[0].fill_between(curve.step, curve.low, curve.high, color=color, alpha=0.2)
        else:  # one seed: its own curve
            axes[0].plot(group_runs[0].steps, group_runs[0].returns, color=color, label=f"{label} (1)")
        mine = episodes[episodes.label == label]
        for _, seed_episodes in mine.groupby("seed", dropna=False):
            smoothed = _smoothed(seed_episodes["return"].to_numpy(), window)
            axes[1].plot(seed_episodes.episode, smoothed, color=color, lw=0.9, alpha=0.8)
            axes[2].plot(seed_episodes.step, smoothed, color=color, lw=0.9, alpha=0.8)
            if falls and seed_episodes.fell.notna().any():
                fell = seed_episodes.fell.fillna(0).cumsum()
                axes[3].plot(seed_episodes.step, fell, color=color, lw=0.9, alpha=0.8)
    for label, values in PUBLISHED.get(env, {}).items():
        shown = {s: v for s, v in values.items() if s <= max(r.steps[-1] for g in labels.values() for r in g)}
        if shown:
            axes[0].scatter(list(shown), list(shown.values()), marker="x", color="k", zorder=5)
            for step, value in shown.items():
                axes[0].annotate(label.split()[0], (step, value), fontsize=7, xytext=(3, 3), textcoords="offset points")
    axes[0].set(title=f"{env}: evaluation return, IQM and 95% CI", xlabel="env steps", ylabel="return")
    axes[1].set(title=f"training return per episode (mean of {window})", xlabel="training episode", ylabel="return")
    axes[2].set(title="the same, against env steps", xlabel="env steps", ylabel="return")
    if falls:
        axes[3].set(title="training episodes ended by a fall, cumulated", xlabel="env steps", ylabel="episodes")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cbdpi.analysis", description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", help="run directories or folders holding them")
    parser.add_argument("--out", type=Path, required=True, help="prefix: writes <out>.md and <out>_<env>.png")
    parser.add_argument(
        "--steps", action="append", default=[], help="env steps of the table's columns, e.g. ENV=25000,50000"
    )
    parser.add_argument(
        "--reference",
        action="append",
        default=[],
        help="a label (after --name) whose probability of improvement on each other label is shown, "
        "in every env that has it (repeatable; default: cbdpi)",
    )
    parser.add_argument(
        "--commit",
        action="append",
        default=[],
        metavar="LABEL:COMMIT",
        help="the commit of a label's runs whose logs do not record it (repeatable)",
    )
    parser.add_argument(
        "--train-crossing",
        action="append",
        default=[],
        metavar="ENV=RETURN[,ENV=RETURN]",
        help=f"training-return landmarks of the training table (default: {TRAIN_CROSSINGS})",
    )
    parser.add_argument(
        "--threshold",
        action="append",
        default=[],
        metavar="ENV=RETURN",
        help=f"the evaluation return whose first step the training table gives (default: {THRESHOLDS})",
    )
    parser.add_argument("--train-window", type=int, default=SMOOTH, help="training episodes per trailing mean")
    parser.add_argument(
        "--name",
        action="append",
        default=[],
        metavar="[ENV:]LABEL=NAME",
        help="show a label under another name, e.g. a long list of overrides as 'cbdpi (tuned)', in every env "
        "or, after 'ENV:', in that env only (repeatable)",
    )
    args = parser.parse_args(argv)
    try:
        steps = dict(parse_steps(value) for value in args.steps)
        crossings = parse_crossings(args.train_crossing) if args.train_crossing else None
        thresholds = parse_thresholds(args.threshold) if args.threshold else None
    except (ValueError, argparse.ArgumentTypeError) as err:
        parser.error(str(err))
    if args.train_window < 1:
        parser.error(f"--train-window {args.train_window}: must be >= 1 episode")
    try:
        runs = load_runs(args.paths)
    except NoRunsError as err:
        print(f"cbdpi.analysis: error: {err}", file=sys.stderr)
        return 2
    names = parse_names(args.name, {run.env for run in runs})
    unknown = sorted(
        f"{env}:{label}" if env else label
        for env, label in set(names) - {(env, run.label) for run in runs for env in (None, run.env)}
    )
    if unknown or len(names) < len(args.name):
        parser.error(
            f"--name: no label {', '.join(map(repr, unknown)) or 'given'}; "
            "expected [ENV:]LABEL=NAME of a label the runs have"
        )
    for run in runs:
        run.label = names.get((run.env, run.label), names.get((None, run.label), run.label))
    references = args.reference or ["cbdpi"]
    missing = sorted(set(args.reference) - {run.label for run in runs})
    if missing:
        parser.error(f"--reference: no label {', '.join(map(repr, missing))} among the runs (after --name)")
    episodes = episode_table(runs)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for env, labels in group(runs).items():
        plot_env(env, labels, episodes[episodes.env == env], Path(f"{args.out}_{env}.png"), args.train_window)
    commits = dict(item.rsplit(":", 1) for item in args.commit if ":" in item)
    tables = format_tables(runs, steps, references, commits, crossings, thresholds, args.train_window)
    Path(f"{args.out}.md").write_text(tables)
    print(f"cbdpi.analysis: {len(runs)} runs; wrote {args.out}.md and {len(group(runs))} figure(s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
