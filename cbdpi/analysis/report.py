"""Algorithms compared across seeds with the field's statistics: rliable's interquartile mean
(IQM), stratified-bootstrap 95% confidence intervals and the probability of improvement
(Agarwal et al., NeurIPS 2021), the mean difference seed by seed, and the paper's own views
(training return per episode, falls).

    python -m cbdpi.analysis docs/runs/BipedalWalker-v3 docs/runs/Pendulum-v1 --out docs/peers

Each path is a run directory or a folder holding them (``cbdpi.analysis.runs``). Runs group by
env and label. Writes ``<out>.md`` (per env: a verdict, the evaluation table, the probability of
improvement of each reference label, the training episodes and falls, one row per run) and per
env the figures ``<out>_<env>[_<name>].png`` (evaluation IQM, training return, falls; at most
six labels a figure). What to compare with (published numbers, thresholds, the table's steps) is
``anchors.yaml`` beside this module; which labels are references and which share a figure, the
``report`` section of a ``runs.yaml`` above the runs (default: labels starting with "cbdpi" are
the references, figures of six labels in order).

An interval is a 95% CI only from 5 seeds on; with 2-4 seeds a cell gives the IQM and the range
of the seeds' own values (an IQM of 3 seeds trims none: it is their mean; of 4, the mean of the
middle two). A run scores at a step only if it was evaluated there or around it (``RunRecord.value_at``):
every cell names its number of seeds.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from cbdpi.analysis.runs import (
    EXACT,
    FROM_BATCH_MEANS,
    RUNS_FILE,
    NoRunsError,
    RunRecord,
    load_runs,
)
from cbdpi.endings import FALL_RETURN_MAX

ANCHORS = yaml.safe_load(Path(__file__).with_name("anchors.yaml").read_text())
REPS = int(ANCHORS["bootstrap_reps"])
WINDOW = int(ANCHORS["train_window"])
MIN_SEEDS_FOR_CI = 5  # fewer: a bootstrap "interval" is the seeds' own spread, not a 95% CI
FIGURE_LABELS = 6  # labelled lines a figure holds at most


def env_anchors(env: str) -> dict:
    return ANCHORS["envs"].get(env, {})


def _rliable():
    # imported on use: rliable pulls in arch/statsmodels (a second of import)
    from rliable import library as rly
    from rliable import metrics

    return rly, metrics


# ------------------------------------------------------------------ statistics


def scores_at(runs: Sequence[RunRecord], step: float) -> np.ndarray:
    """(runs with a score at ``step``, 1 task) evaluation returns, rliable's layout."""
    values = [v for v in (run.value_at(step) for run in runs) if v is not None]
    return np.asarray(values, dtype=float).reshape(-1, 1)


_BOOTSTRAPS: dict = {}  # one table asks for one cell's interval several times (the verdict, the tables)


def _bootstrap(scores, statistic, reps: int, seed: int) -> tuple[float, float, float]:
    """``statistic`` of ``scores`` (runs x tasks, or a tuple of such for a two-sample statistic)
    and its stratified-bootstrap 95% interval, rliable's."""
    arrays = scores if isinstance(scores, tuple) else (scores,)
    key = (getattr(statistic, "__name__", None), reps, seed, *(a.tobytes() + bytes(a.shape) for a in arrays))
    if key[0] not in (None, "<lambda>") and key in _BOOTSTRAPS:
        return _BOOTSTRAPS[key]
    rly, _ = _rliable()
    np.random.seed(seed)  # rliable draws from numpy's global generator: the same table every time
    point, interval = rly.get_interval_estimates({"s": scores}, statistic, reps=reps)
    low, high = np.ravel(interval["s"])
    _BOOTSTRAPS[key] = result = float(np.ravel(point["s"])[0]), float(low), float(high)
    return result


def iqm(scores: np.ndarray) -> float:
    return float(_rliable()[1].aggregate_iqm(scores))


def iqm_interval(scores: np.ndarray, reps: int = REPS, seed: int = 0) -> tuple[float, float, float]:
    """IQM of ``scores`` (runs x tasks) and its stratified-bootstrap 95% interval."""
    return _bootstrap(scores, _iqm_statistic, reps, seed)


def _iqm_statistic(scores: np.ndarray) -> np.ndarray:
    return np.array([_rliable()[1].aggregate_iqm(scores)])


def _mean_statistic(differences: np.ndarray) -> np.ndarray:
    return np.array([differences.mean()])


def band(scores: np.ndarray, reps: int = REPS) -> tuple[float, float, float]:
    """IQM and what is drawn around it: the 95% interval from ``MIN_SEEDS_FOR_CI`` seeds on, the
    lowest and highest seed below that."""
    if len(scores) >= MIN_SEEDS_FOR_CI:
        return iqm_interval(scores, reps)
    return iqm(scores), float(scores.min()), float(scores.max())


def paired_scores(
    x_runs: Sequence[RunRecord], y_runs: Sequence[RunRecord], step: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The scores at ``step`` of the seeds both groups have, row i of each the same seed (two
    empty arrays where they share none); None where a run's seed is unknown or a group has a seed
    twice, so that seeds cannot pair. A run's seed fixes its evaluation's start states
    (``cbdpi.evaluation``), which on Pendulum-v1 move a converged policy's return far more than
    the algorithm does (docs/implementation.md), so runs of one seed compare like with like."""

    def by_seed(runs: Sequence[RunRecord]) -> dict[int, float] | None:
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
    return _bootstrap(x - y, _mean_statistic, reps, seed)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS, seed: int = 0):
    """P(a run of X scores above a run of Y), with its stratified-bootstrap 95% interval."""
    return _bootstrap((x, y), _rliable()[1].probability_of_improvement, reps, seed)


# ------------------------------------------------------------------ cells


def seeds_text(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def iqm_cell(values: Sequence[float | None]) -> str:
    """``IQM [95% CI] (n seeds)`` from 5 seeds, ``IQM (n seeds: lowest to highest)`` below."""
    scores = np.asarray([v for v in values if v is not None], dtype=float).reshape(-1, 1)
    n = len(scores)
    if n == 0:
        return "–"
    if n == 1:
        return f"{scores[0, 0]:.0f} (1 seed)"
    if n < MIN_SEEDS_FOR_CI:
        return f"{iqm(scores):.0f} ({n} seeds: {scores.min():.0f} to {scores.max():.0f})"
    value, low, high = iqm_interval(scores)
    return f"{value:.0f} [{low:.0f}, {high:.0f}] ({n} seeds)"


def difference_cell(x: np.ndarray, y: np.ndarray) -> str:
    """The mean of the paired differences ``x - y``: its 95% interval from 5 seeds, the seeds'
    lowest and highest difference below."""
    d, n = (x - y).ravel(), len(x)
    if n == 0:
        return "–"
    if n < MIN_SEEDS_FOR_CI:
        spread = f": {d.min():+.0f} to {d.max():+.0f}" if n > 1 else ""
        return f"{d.mean():+.0f} ({seeds_text(n)}{spread})"
    mean, low, high = paired_difference(x, y)
    return f"{mean:+.0f} [{low:+.0f}, {high:+.0f}] ({n} seeds)"


def _steps_cell(steps: Sequence[int | None]) -> str:
    """``median (each seed's step; reached/seeds)``: with 3-5 seeds a median alone hides the spread."""
    reached = sorted(s for s in steps if s is not None)
    median = f"{np.median(reached):.0f}" if reached else "–"
    each = f"{', '.join(map(str, reached))}; " if len(reached) > 1 else ""
    return f"{median} ({each}{len(reached)}/{len(steps)})"


def _k(step: float) -> str:
    return f"{step / 1000:g}k"


def _or_dash(value: float | None) -> str:
    return "–" if value is None or pd.isna(value) else f"{value:.0f}"


def _markdown(rows: list[dict]) -> str:
    return pd.DataFrame(rows).to_markdown(index=False, disable_numparse=True)


def group(runs: Sequence[RunRecord]) -> dict[str, dict[str, list[RunRecord]]]:
    """env -> label -> runs, labels in order of first appearance."""
    grouped: dict[str, dict[str, list[RunRecord]]] = {}
    for run in runs:
        grouped.setdefault(run.env, {}).setdefault(run.label, []).append(run)
    return grouped


def commit_text(runs: Sequence[RunRecord]) -> str:
    commits = sorted(
        {f"`{run.commit}`" + (f" ({run.commit_note})" if run.commit_note else "") for run in runs if run.commit}
    )
    return ", ".join(commits) or "not recorded"


def falls_after(runs: Sequence[RunRecord], step: float) -> tuple[int, int, int]:
    """(falls, training episodes, seeds counted) of the episodes that ended after ``step``, over
    the runs whose falls are known."""
    known = [run for run in runs if run.falls_known]
    ended = pd.concat([run.episodes.loc[run.episodes["step"] > step, "fell"] for run in known]) if known else []
    return int(np.nansum(ended)), int(pd.notna(ended).sum()) if known else 0, len(known)


def _falls_cell(runs: Sequence[RunRecord], step: float) -> str:
    falls, episodes, known = falls_after(runs, step)
    if not known:
        return "–"
    share = f" ({100 * falls / episodes:.0f}%)" if episodes else ""
    seeds = seeds_text(known) + ("" if known == len(runs) else f" of {len(runs)}")
    return f"{falls} of {episodes}{share}, {seeds}"


def _sources(runs: Sequence[RunRecord]) -> str:
    sources = {run.episodes_source for run in runs if run.episodes_source}
    return " and ".join(sorted(sources)) or "–"


def with_falls(labels: dict[str, list[RunRecord]]) -> bool:
    """Whether the env's falls are known for any run (``cbdpi.endings``; none on Pendulum-v1)."""
    return any(run.falls_known for runs in labels.values() for run in runs)


def _hours(runs: Sequence[RunRecord]) -> str:
    """Median wall time per 100k env steps of the finished runs."""
    hours = [run.seconds / run.frames * 1e5 / 3600 for run in runs if run.seconds and run.frames]
    return f"{np.median(hours):.1f}" if hours else "–"


def _grad_steps(runs: Sequence[RunRecord]) -> str:
    done = [run.updates * run.critic_steps_per_update / run.frames for run in runs if run.updates and run.frames]
    return f"{np.median(done):.2f}" if done else "–"


# ------------------------------------------------------------------ tables


def format_tables(
    runs: Sequence[RunRecord], references: dict[str, Sequence[str]] | None = None, steps: dict | None = None
) -> str:
    """The markdown of every env (see the module docstring). ``references``: env -> labels
    (default: the labels starting with "cbdpi"); ``steps``: env -> the table's steps (default:
    ``anchors.yaml``'s, else each env's last evaluation)."""
    out = []
    for env, labels in group(runs).items():
        anchors = env_anchors(env)
        env_runs = [run for group_runs in labels.values() for run in group_runs]
        env_steps = list((steps or {}).get(env) or anchors.get("steps") or [int(max(r.steps[-1] for r in env_runs))])
        refs = (references or {}).get(env)
        refs = (
            [r for r in refs if r in labels]
            if refs is not None
            else [x for x in labels if x.lower().startswith("cbdpi")]
        )
        out.append(f"## {env}\n")
        verdict = verdict_table(labels, refs, anchors.get("verdict", env_steps[-1:]))
        if verdict:
            out.append(verdict)
        out.append(evaluation_table(env, labels, env_steps))
        for reference in refs:
            out.append(improvement_table(labels, reference, env_steps))
        out.append(training_table(env, labels, env_steps))
        out.append(seed_table(labels, env_steps))
        out.append("")
    return "\n".join(out) + "\n"


def verdict_table(labels: dict[str, list[RunRecord]], references: Sequence[str], budgets: Sequence[int]) -> str:
    """Per budget: the label with the highest IQM (of those with 2 seeds or more there), the next
    one, and the best reference label, each gap seed by seed on the seeds both have."""
    rows = []
    for step in budgets:
        scored = {label: scores_at(runs, step) for label, runs in labels.items()}
        ranked = sorted((label for label, s in scored.items() if len(s) >= 2), key=lambda lb: -iqm(scored[lb]))
        if not ranked:
            continue
        best_ref = next((label for label in ranked if label in references), None)

        def gap(a: str, b: str | None, step: float = step) -> str:
            if b is None or a == b:
                return "–"
            pairs = paired_scores(labels[a], labels[b], step)
            return difference_cell(*pairs) if pairs is not None and len(pairs[0]) else "–"

        leader, second = ranked[0], (ranked[1] if len(ranked) > 1 else None)
        rows.append(
            {
                "budget": _k(step),
                "leads (IQM)": f"{leader}: {iqm_cell(scored[leader].ravel())}",
                "next": f"{second}: {iqm_cell(scored[second].ravel())}" if second else "–",
                "lead over next, seed by seed": gap(leader, second),
                "best CBDPI": f"{best_ref}: {iqm_cell(scored[best_ref].ravel())}" if best_ref else "–",
                "leader − best CBDPI, seed by seed": gap(leader, best_ref),
            }
        )
    if not rows:
        return ""
    return (
        "Verdict: per budget (env steps), the label with the highest IQM of the evaluation return, the next, and the "
        "best CBDPI label; a gap is the mean difference on the seeds both labels have (a seed fixes the evaluation's "
        f"start states) with its 95% interval from {MIN_SEEDS_FOR_CI} seeds, the seeds' lowest and highest "
        "difference below.\n\n" + _markdown(rows) + "\n"
    )


def evaluation_table(env: str, labels: dict[str, list[RunRecord]], env_steps: list[int]) -> str:
    rows = []
    for label, runs in labels.items():
        row = {"label": label, "seeds": str(len(runs)), "commit": commit_text(runs)}
        row |= {_k(s): iqm_cell([run.value_at(s) for run in runs]) for s in env_steps}
        cpus = sorted({run.cpu for run in runs if run.cpu})
        row |= {"h / 100k steps": _hours(runs), "CPU (core)": "; ".join(cpus) or "not recorded"}
        row["critic gradient steps / env step"] = _grad_steps(runs)
        rows.append(row)
    published = env_anchors(env).get("published") or {}
    for label, values in (published.get("agents") or {}).items():
        row = {"label": f"{label}: published, not measured here", "seeds": "1", "commit": "–"}
        row |= {_k(s): f"{values[s]:.0f}" if s in values else "–" for s in env_steps}
        rows.append(row | {"h / 100k steps": "–", "CPU (core)": "–", "critic gradient steps / env step": "–"})
    notes = [
        f"Cells: IQM of the evaluation return [stratified-bootstrap 95% CI] from {MIN_SEEDS_FOR_CI} seeds, "
        "IQM (the seeds' lowest to highest) below; h / 100k steps: median wall time per 100k env steps of the "
        "finished runs, one thread each, on the CPU named (every core shared with other runs: wall times compare "
        "only on one CPU); critic gradient steps: of each critic (a peer's update is one gradient step of each "
        "network, CBDPI's a pass of Algorithm 1, `schedule.critic_gradient_steps` of each critic)."
    ]
    if published.get("final"):
        notes.append(f"{published['final']} (published, not measured here).")
    return _markdown(rows) + "\n\n" + "\n".join(notes) + "\n"


def improvement_table(labels: dict[str, list[RunRecord]], reference: str, env_steps: list[int]) -> str:
    """P(reference > label) on the seeds both have, and the mean paired difference of their
    returns; where seeds cannot pair (``paired_scores`` None), P over every run, marked unpaired."""
    p_rows, d_rows, scored = [], [], False
    for label, other in labels.items():
        if label == reference:
            continue
        p_row, d_row = {"label": label}, {"label": label}
        for step in env_steps:
            pairs = paired_scores(labels[reference], other, step)
            x, y = pairs or (scores_at(labels[reference], step), scores_at(other, step))
            if len(x) < 2 or len(y) < 2:
                p_row[_k(step)] = d_row[_k(step)] = "–"
                continue
            scored = True
            compared = seeds_text(len(x)) if pairs else f"{len(x)} vs {len(y)} runs, unpaired"
            if min(len(x), len(y)) < MIN_SEEDS_FOR_CI:
                p_row[_k(step)] = f"{_rliable()[1].probability_of_improvement(x, y):.2f} ({compared})"
            else:
                p, low, high = probability_of_improvement(x, y)
                p_row[_k(step)] = f"{p:.2f} [{low:.2f}, {high:.2f}] ({compared})"
            d_row[_k(step)] = difference_cell(x, y) if pairs else "–"
        p_rows.append(p_row)
        d_rows.append(d_row)
    if not scored:
        return f"\nP({reference} > label): not given, no step has 2 seeds of {reference} that another label has too.\n"
    return (
        f"\n### {reference} against each label\n\n"
        f"P({reference} > label): the probability that a run of {reference} scores above a run of the label at "
        f"the step, on the seeds both have [95% CI from {MIN_SEEDS_FOR_CI} seeds; below, the estimate alone]; "
        "0.5 = no difference.\n\n"
        + _markdown(p_rows)
        + f"\n\n{reference} − label, seed by seed: the mean difference of the evaluation return on the same seeds "
        f"[percentile-bootstrap 95% CI over the seeds from {MIN_SEEDS_FOR_CI} seeds; with 5 it covers less; below 5, "
        "the seeds' lowest and highest difference]; 0 = no difference.\n\n" + _markdown(d_rows) + "\n"
    )


def training_table(env: str, labels: dict[str, list[RunRecord]], env_steps: list[int]) -> str:
    """The paper's view: the training return (the mean of ``WINDOW`` consecutive episodes, at the
    step the last of them ended), the first step it crosses each landmark, the first evaluation
    at the threshold, and the falls."""
    if not any(len(run.episodes) for runs in labels.values() for run in runs):
        return ""
    anchors = env_anchors(env)
    crossings, threshold = anchors.get("train_crossings") or [], anchors.get("threshold")
    after = anchors.get("falls_after", env_steps[0])
    falls = with_falls(labels)
    rows = []
    for label, runs in labels.items():
        row = {"label": label}
        row |= {f"train @ {_k(s)}": iqm_cell([run.smoothed_train_at(s, WINDOW) for run in runs]) for s in env_steps}
        row |= {
            f"train ≥ {v:g}": _steps_cell([run.first_smoothed_train_step(v, WINDOW) for run in runs]) for v in crossings
        }
        if threshold is not None:
            row[f"eval ≥ {threshold:g}"] = _steps_cell([run.first_step_reaching(threshold) for run in runs])
        if falls:
            row[f"falls after {_k(after)}"] = _falls_cell(runs, after)
            row["episodes from"] = _sources(runs)
        rows.append(row)
    notes = [
        f"the return of {WINDOW} consecutive training episodes, IQM as above",
        "train ≥ X: the first env step at which it is ≥ X, the median over the seeds that crossed (each one's step; "
        "crossed/seeds)",
    ]
    if threshold is not None:
        notes.append(f"eval ≥ {threshold:g}: the first evaluation step at that return or better")
    if falls:
        notes.append(falls_note(env, after))
    return "\n### Training episodes\n\n" + "; ".join(notes) + ".\n\n" + _markdown(rows) + "\n"


def falls_note(env: str, after: int) -> str:
    limit = FALL_RETURN_MAX.get(env)
    old = (
        f"; from {FROM_BATCH_MEANS} (runs that logged, per collector batch, the means over the episodes it ended): "
        f"a terminated episode that scored at most {limit:g}, the most a fall can (`cbdpi.endings`), each of a batch's "
        "episodes with the batch's mean return (an approximation: a batch of a peer's 50 frames that ended a fall and "
        "a finished walk counts as two of its mean)"
        if limit is not None
        else ""
    )
    return (
        f"falls after {_k(after)}: training episodes that ended in a fall after {_k(after)} env steps, of all that "
        f"ended then, summed over the seeds; from {EXACT}: the episodes whose ending the env named a fall{old}"
    )


def seed_table(labels: dict[str, list[RunRecord]], env_steps: list[int]) -> str:
    """One row per run: the numbers an IQM over a few seeds hides."""
    falls = with_falls(labels)
    rows = []
    for label, runs in labels.items():
        for run in sorted(runs, key=lambda r: (r.seed is None, r.seed)):
            train_steps, train_values = run.smoothed_train(WINDOW)
            row = {
                "label": label,
                "seed": _or_dash(run.seed),
                "commit": run.commit or "?",
                "frames": _or_dash(run.frames),
            }
            row["eval @ " + " / ".join(map(_k, env_steps))] = " / ".join(_or_dash(run.value_at(s)) for s in env_steps)
            row[f"train (last {WINDOW} episodes, at step)"] = (
                f"{train_values[-1]:.0f} ({train_steps[-1]:.0f})" if len(train_steps) else "–"
            )
            if falls:
                fell = run.episodes["fell"]
                row["falls (all episodes)"] = (
                    f"{int(np.nansum(fell))} of {int(fell.notna().sum())}" if run.falls_known else "–"
                )
            row["hours"] = "–" if not run.seconds else f"{run.seconds / 3600:.2f}"
            rows.append(row)
    return "\n### Per seed\n\n" + _markdown(rows) + "\n"


# ------------------------------------------------------------------ figures


def _seeds_legend(label: str, counts: pd.Series) -> str:
    """``label (n seeds)``, or, where seeds stop early, ``label (n seeds, m from 95k)``."""
    first, last = int(counts.iloc[0]), int(counts.iloc[-1])
    if first == last:
        return f"{label} ({seeds_text(first)})"
    since = counts.index[(counts != first).to_numpy().argmax()]
    return f"{label} ({seeds_text(first)}, {last} from {_k(since)})"


def eval_curve(runs: Sequence[RunRecord], reps: int = 300) -> pd.DataFrame:
    """IQM and its band (``band``) at every evaluation step where at least 2 runs have a score."""
    rows = []
    for step in np.unique(np.concatenate([run.steps for run in runs])):
        scores = scores_at(runs, step)
        if len(scores) >= 2:
            value, low, high = band(scores, reps)
            rows.append({"step": step, "iqm": value, "low": low, "high": high, "seeds": len(scores)})
    return pd.DataFrame(rows, columns=["step", "iqm", "low", "high", "seeds"])


def episode_curves(runs: Sequence[RunRecord], grid: np.ndarray, window: int = WINDOW) -> pd.DataFrame:
    """Per run and env step of ``grid``: the smoothed training return and the falls so far (NaN
    past the run's end); columns step, run, train, falls."""
    rows = []
    for run in runs:
        episodes = run.episodes
        if not len(episodes):
            continue
        ends = episodes["step"].to_numpy(dtype=float)
        smoothed = episodes["return"].astype(float).rolling(window, min_periods=window).mean().to_numpy()
        falls = episodes["fell"].fillna(0).cumsum().to_numpy() if run.falls_known else np.full(len(ends), np.nan)
        reached = run.frames if run.frames is not None else ends[-1]
        for step in grid[grid <= reached]:
            index = np.searchsorted(ends, step, side="right") - 1
            rows.append(
                {
                    "step": step,
                    "run": str(run.path),
                    "train": smoothed[index] if index >= 0 else np.nan,
                    "falls": falls[index] if index >= 0 else 0.0,
                }
            )
    return pd.DataFrame(rows, columns=["step", "run", "train", "falls"])


def env_figure(env: str, labels: dict[str, list[RunRecord]], reps: int = 300, window: int = WINDOW):
    """One figure: the evaluation return's IQM with its band (rliable's sample-efficiency plot),
    the training return and, where the env has falls, the falls so far, each the mean over the
    label's seeds; one line per label (at most ``FIGURE_LABELS``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from rliable import plot_utils

    falls = with_falls(labels)
    panels = 3 if falls else 2
    fig = Figure(figsize=(5.2 * panels, 4.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, panels)
    longest = max(run.frames or run.steps[-1] for runs in labels.values() for run in runs)
    grid = np.linspace(0, longest, 201)
    for index, (label, runs) in enumerate(labels.items()):
        color = f"C{index % 10}"
        curve = eval_curve(runs, reps)
        if len(curve):
            legend = _seeds_legend(label, curve.set_index("step")["seeds"])
            plot_utils.plot_sample_efficiency_curve(
                curve.step.to_numpy(),
                {legend: curve.iqm.to_numpy()},
                {legend: np.stack([curve.low, curve.high])},
                colors={legend: color},
                ax=axes[0],
                marker="",
                linewidth=1.8,
                xlabel="env steps",
                ylabel="evaluation return",
                labelsize="medium",
                ticklabelsize="small",
            )
        else:  # one seed: its own curve
            axes[0].plot(runs[0].steps, runs[0].returns, color=color, lw=1.8, label=f"{label} (1 seed)")
        curves = episode_curves(runs, grid, window)
        # only where every seed has got to: a mean over fewer seeds would jump where one stops
        per_step = curves.groupby("step").agg(train=("train", "mean"), falls=("falls", "mean"), runs=("run", "size"))
        per_step = per_step[per_step["runs"] == curves["run"].nunique()]
        axes[1].plot(per_step.index, per_step["train"], color=color, lw=1.5)
        if falls and per_step["falls"].notna().any():
            axes[2].plot(per_step.index, per_step["falls"], color=color, lw=1.5)
    for label, values in ((env_anchors(env).get("published") or {}).get("agents") or {}).items():
        shown = {s: v for s, v in values.items() if s <= longest}
        if shown:
            axes[0].scatter(list(shown), list(shown.values()), marker="x", color="k", zorder=5)
            for step, value in shown.items():
                axes[0].annotate(label, (step, value), fontsize=7, xytext=(3, 3), textcoords="offset points")
    axes[0].set_title(
        f"{env}: evaluation return, IQM\n(band: 95% CI from 5 seeds, the seeds' range below)", fontsize=10
    )
    axes[1].set_title(
        f"training return (mean of {window} episodes),\nmean over seeds, to the shortest seed", fontsize=10
    )
    axes[1].set(xlabel="env steps", ylabel="return")
    if falls:
        axes[2].set_title(
            "training episodes ended by a fall so far,\nmean over seeds, to the shortest seed", fontsize=10
        )
        axes[2].set(xlabel="env steps", ylabel="falls")
    axes[0].legend(fontsize=8, loc="upper left")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figure_groups(labels: dict[str, list[RunRecord]], figures: list[dict] | None) -> list[tuple[str, list[str]]]:
    """(name, labels) of each figure: the ``report`` section's, else the labels in sixes."""
    if figures:
        return [(f.get("name", ""), [label for label in f["labels"] if label in labels]) for f in figures]
    names = list(labels)
    return [
        ("" if i == 0 else str(i + 1), names[k : k + FIGURE_LABELS])
        for i, k in enumerate(range(0, len(names), FIGURE_LABELS))
    ]


# ------------------------------------------------------------------ the command


def report_settings(paths: Sequence[Path]) -> dict:
    """The ``report`` section of the ``runs.yaml`` in or above each path (env -> references, figures)."""
    settings = {}
    for path in paths:
        for above in [path.resolve(), *path.resolve().parents]:
            if (above / RUNS_FILE).is_file():
                settings |= (yaml.safe_load((above / RUNS_FILE).read_text()) or {}).get("report") or {}
                break
    return settings


def error(message: str) -> int:
    print(f"cbdpi: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cbdpi.analysis", description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="+", type=Path, help="run directories or folders holding them")
    parser.add_argument("--out", type=Path, required=True, help="prefix: writes <out>.md and <out>_<env>[_<name>].png")
    args = parser.parse_args(argv)
    try:
        runs = load_runs(args.paths)
    except NoRunsError as err:
        return error(str(err))
    settings = report_settings(args.paths)
    grouped = group(runs)
    for env, env_settings in settings.items():
        named = [
            *(env_settings.get("references") or []),
            *(lb for f in env_settings.get("figures") or [] for lb in f["labels"]),
        ]
        missing = sorted(set(named) - set(grouped.get(env, {}))) if env in grouped else []
        if missing:
            return error(f"{RUNS_FILE}: report of {env} names labels no run has: {', '.join(map(repr, missing))}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    for env, labels in grouped.items():
        for name, shown in figure_groups(labels, (settings.get(env) or {}).get("figures")):
            fig = env_figure(env, {label: labels[label] for label in shown})
            fig.savefig(f"{args.out}_{env}{'_' + name if name else ''}.png", dpi=80)
            written += 1
    references = {env: s.get("references") for env, s in settings.items() if s.get("references") is not None}
    Path(f"{args.out}.md").write_text(format_tables(runs, references))
    print(f"cbdpi.analysis: {len(runs)} runs; wrote {args.out}.md and {written} figure(s)", file=sys.stderr)
    return 0
