"""What a stored Optuna study found, read from its sweep directory (``optuna.db`` and each trial's
``trial.json``): its best trial as ``train.py`` overrides, its Pareto front of return against
compute, each setting's importance (Optuna's mean-decrease-in-impurity evaluator) and every
trial with its seeds' values; and a study written out and rebuilt, so a replaced machine loses
only the trials in flight.

    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1              # one JSON line
    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --overrides  # the best trial's overrides
    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --export docs/runs/studies/cbdpi_Pendulum-v1
    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --restore docs/runs/studies/cbdpi_Pendulum-v1
    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --figure docs/study_Pendulum-v1.png
    python -m cbdpi.study docs/runs/studies/cbdpi_Pendulum-v1 --markdown   # from an export: its tables
    python -m cbdpi.study docs/runs/studies/cbdpi_Pendulum-v1 --transfer docs/runs/studies/cbdpi_<env> ...
    python -m cbdpi.study docs/runs/studies/cbdpi_Pendulum-v1 --document docs/studies.md --transfer ...

A one-setting sensitivity curve around the best trial is a plain Hydra sweep over that setting's
values and the study's seeds, every other setting at the best trial's value, in
``<sweep dir>/sensitivity_<setting>`` (``--sensitivity NAME`` or ``NAME=V1,V2`` prints its
arguments, ``--sensitivity-top K`` those of the K settings that explain the most of the return;
``--figure`` draws each curve found):

    python train.py -m hydra/launcher=parallel hydra.launcher.n_jobs=2 \
        $(python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --sensitivity critics=1,2,4)

``--export`` writes ``study.json`` (the report, with each setting's search distribution) and
copies the runs' small files (``cbdpi.export``: logs, configs, summaries, trial.json). ``--restore`` makes a new
``optuna.db`` in the sweep directory holding the export's complete trials: the study's command
then runs only the trials it still lacks. The best trial's overrides are what a fresh-seed check
runs with:

    python train.py -m $(python -m cbdpi.study <sweep dir> --overrides) env=Pendulum-v1 seed=5,6,7 ...
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import sys
from collections.abc import Sequence

STORAGE_FILE = "optuna.db"  # conf/search/: the study lives in its sweep directory
TRIAL_FILE = "trial.json"  # hydra_plugins/cbdpi_study: a trial's seeds' values and its cost
EXPORT_FILE = "study.json"
SENSITIVITY_PREFIX = "sensitivity_"  # <sweep dir>/sensitivity_<setting>: a sweep around the best trial
FRESH_SEEDS_DIR = "best_fresh_seeds"  # <sweep dir>/best_fresh_seeds/seed_<n>: the best trial on other seeds


def check_seeds(seeds) -> list[int]:
    """``hydra.sweeper.seeds`` as a list of distinct non-negative ints; a ``ConfigError`` otherwise
    (each seed's run has its own directory, ``seed_<n>``: a seed given twice would share one)."""
    from cbdpi.errors import ConfigError

    given = list(seeds) if isinstance(seeds, Sequence) and not isinstance(seeds, str) else [seeds]
    if not given or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in given):
        raise ConfigError(f"hydra.sweeper.seeds={given}: a trial needs one or more seeds, each an integer >= 0")
    if len(set(given)) != len(given):
        raise ConfigError(f"hydra.sweeper.seeds={given}: a seed given twice would run twice in one directory")
    return given


def _storage(sweep_dir: str) -> str:
    return f"sqlite:///{os.path.abspath(os.path.join(sweep_dir, STORAGE_FILE))}"


def load_study(sweep_dir: str, study_name: str | None = None):
    """The study stored in ``<sweep_dir>/optuna.db`` (the only one there, unless ``study_name``)."""
    import optuna

    from cbdpi.errors import ConfigError

    if not os.path.isfile(os.path.join(sweep_dir, STORAGE_FILE)):
        raise ConfigError(f"{sweep_dir!r}: no {STORAGE_FILE} there: not a study's sweep directory")
    names = [s.study_name for s in optuna.get_all_study_summaries(_storage(sweep_dir))]
    if study_name is None and len(names) != 1:
        raise ConfigError(f"{sweep_dir!r}: holds the studies {names}: name one with --study-name")
    return optuna.load_study(study_name=study_name or names[0], storage=_storage(sweep_dir))


def _overrides(params: dict) -> list[str]:
    """``train.py`` overrides setting ``params``, in the order of their names."""
    return [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in sorted(params.items())]


def trial_records(sweep_dir: str) -> list[dict]:
    """Every ``trial.json`` under the sweep directory, each with its overrides as a dict."""
    records = []
    for path in sorted(glob.glob(os.path.join(sweep_dir, "*", TRIAL_FILE))):
        with open(path) as f:
            record = json.load(f)
        record["settings"] = dict(o.split("=", 1) for o in record["overrides"])
        record["directory"] = os.path.dirname(path)
        # wall time, where the seeds' summaries are there: machine- and load-dependent, unlike the
        # counted GFLOPs, but what small networks cost is mostly per-step overhead FLOPs miss
        speeds = []
        for summary in sorted(glob.glob(os.path.join(os.path.dirname(path), "seed_*", "summary.json"))):
            with open(summary) as f:
                done = json.load(f)
            if done.get("frames"):
                speeds.append(done["seconds"] / done["frames"])
        record["seconds_per_env_step"] = sum(speeds) / len(speeds) if speeds else None
        records.append(record)
    return records


def _record(trial, records: list[dict]) -> dict:
    """The ``trial.json`` of the trial whose settings are ``trial.params`` ({} if not recorded)."""
    for record in records:
        if all(record["settings"].get(k) == str(v) for k, v in trial.params.items()):
            return record
    return {}


def _seeds(trial, records: list[dict]) -> dict | None:
    """The seeds' values of the trial whose settings are ``trial.params`` (None if not recorded)."""
    return _record(trial, records).get("seeds")


def best_trial(study):
    """The complete trial with the best first objective (the return), or None."""
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not complete:
        return None
    sign = 1 if study.directions[0].name == "MAXIMIZE" else -1
    return max(complete, key=lambda t: sign * t.values[0])


def study_report(study, sweep_dir: str | None = None) -> dict:
    """The best trial by return, the Pareto front (with a compute objective), the importances
    (where two or more trials are complete) and every complete trial's objectives, settings and,
    where its ``trial.json`` is there, seeds' values."""
    import optuna
    from optuna.trial import TrialState

    directions = [d.name.lower() for d in study.directions]
    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    report = {"study": study.study_name, "directions": directions, "complete": len(complete)}
    if not complete:
        return report
    records = trial_records(sweep_dir) if sweep_dir else []
    # mean decrease in impurity of a random forest on the trials: Optuna's evaluator that runs with
    # current scikit-learn (optuna 2.10's fANOVA does not); seeded, so a report is reproducible
    evaluator = optuna.importance.MeanDecreaseImpurityImportanceEvaluator(seed=0)
    names = ["return", "gflops"][: len(directions)]

    def entry(t) -> dict:
        item = {"number": t.number, names[0]: t.values[0], **({"gflops": t.values[1]} if len(names) == 2 else {})}
        record = _record(t, records)
        item["seeds"] = record.get("seeds")
        item["seconds_per_env_step"] = record.get("seconds_per_env_step")
        return item

    best = best_trial(study)
    report["best"] = {**entry(best), "overrides": _overrides(best.params)}
    if len(directions) == 2:
        front = sorted(study.best_trials, key=lambda t: t.values[1])
        report["pareto"] = [{**entry(t), "overrides": _overrides(t.params)} for t in front]
    report["importances"] = {}
    if len(complete) >= 2:
        for i, name in enumerate(names):
            values = optuna.importance.get_param_importances(
                study, evaluator=evaluator, target=lambda t, i=i: t.values[i]
            )
            report["importances"][name] = {k: round(v, 3) for k, v in values.items()}
    report["trials"] = [{**entry(t), **t.params} for t in complete]
    return report


def export_study(study, sweep_dir: str, out_dir: str) -> str:
    """``<out_dir>/study.json`` (the report and each setting's search distribution) and the runs'
    small files; the path of study.json."""
    from pathlib import Path

    from cbdpi.export import export_results

    report = full_report(study, sweep_dir)
    os.makedirs(out_dir, exist_ok=True)
    export_results(Path(sweep_dir), Path(out_dir))
    path = os.path.join(out_dir, EXPORT_FILE)
    with open(path, "w") as f:
        json.dump(report, f, indent=1)
    return path


def restore_study(export_dir: str, sweep_dir: str) -> int:
    """A new ``<sweep_dir>/optuna.db`` holding the complete trials of ``<export_dir>/study.json``
    (their numbers, settings and objectives), and the export's run files copied back (trials'
    seeds, finished sensitivity runs, which ``resume=auto`` then skips); the number of trials
    restored."""
    import optuna
    from optuna.distributions import json_to_distribution

    from cbdpi.errors import ConfigError

    path = os.path.join(export_dir, EXPORT_FILE)
    if not os.path.isfile(path):
        raise ConfigError(f"{export_dir!r}: no {EXPORT_FILE} there: not a study's export (--export)")
    if os.path.isfile(os.path.join(sweep_dir, STORAGE_FILE)):
        raise ConfigError(f"{sweep_dir!r}: already holds {STORAGE_FILE}: restore into a directory without a study")
    with open(path) as f:
        saved = json.load(f)
    distributions = {k: json_to_distribution(v) for k, v in saved["distributions"].items()}
    os.makedirs(sweep_dir, exist_ok=True)
    study = optuna.create_study(study_name=saved["study"], storage=_storage(sweep_dir), directions=saved["directions"])
    names = ["return", "gflops"][: len(saved["directions"])]
    for trial in sorted(saved.get("trials", []), key=lambda t: t["number"]):
        params = {k: trial[k] for k in distributions if k in trial}
        study.add_trial(
            optuna.trial.create_trial(
                params=params,
                distributions={k: distributions[k] for k in params},
                values=[trial[n] for n in names],
                user_attrs={"restored_from": trial["number"], "seeds": trial.get("seeds")},
            )
        )
    shutil.copytree(export_dir, sweep_dir, dirs_exist_ok=True, ignore=shutil.ignore_patterns(EXPORT_FILE))
    return len(saved.get("trials", []))


def sensitivity_values(distribution, best):
    """The values a sensitivity curve tries around ``best``, from the setting's search
    ``distribution`` (the best value itself excluded: the study measured it): every other choice of
    a categorical setting; best / 10, / 3 and x 3 of a log-scaled one (x 3 may leave the searched
    range: a best value at its edge asks whether further is better); the range's ends and the
    midpoints to best of a linear one. Floats to 3 significant digits."""
    from optuna.distributions import CategoricalDistribution, LogUniformDistribution

    if isinstance(distribution, CategoricalDistribution):
        return [c for c in distribution.choices if c != best]
    low, high = distribution.low, distribution.high
    if isinstance(distribution, LogUniformDistribution):
        values = [best / 10, best / 3, best * 3]
        values = [v for v in values if v >= low / 3]  # not far below the range either
    else:
        values = [low, (low + best) / 2, (best + high) / 2, high]
    return sorted({float(f"{v:.3g}") for v in values} - {float(f"{best:.3g}")})


SENSITIVITY_RUN_SETTINGS = (  # what a study's search file sets for its runs, carried to the grid
    "collector.total_frames",
    "eval.interval",
    "eval.episodes",
    "checkpoint.interval",
    "threads",
)


def _run_config(run_dir: str):
    """A run's config.yaml (its settings read with ``OmegaConf.select``)."""
    from omegaconf import OmegaConf

    return OmegaConf.load(os.path.join(run_dir, "config.yaml"))


def sensitivity_arguments(study, sweep_dir: str, setting: str) -> list[str]:
    """``train.py -m`` arguments of a one-setting sensitivity sweep around the best trial:
    ``setting`` is ``NAME=V1,V2,...`` or ``NAME`` (values by ``sensitivity_values``). Every other
    searched setting stays at the best trial's value; the env, budget and evaluation are the
    study's, the seeds the study's seeds, each run in ``<sweep dir>/sensitivity_<name>/<value>/
    seed_<n>``. A plain Hydra sweep (``resume=auto``: the same command continues it): a grid is
    no search, and Optuna's grid sampler cannot end an ask-and-tell study."""
    from cbdpi.errors import ConfigError

    name, _, values = setting.partition("=")
    trial = best_trial(study)  # not study_report: its importances are not needed here
    if trial is None:
        raise ConfigError(f"{sweep_dir!r}: no complete trial yet")
    if name not in trial.params:
        raise ConfigError(
            f"--sensitivity {setting!r}: give one of the study's settings as NAME or NAME=V1,V2,... "
            f"({sorted(trial.params)})"
        )
    if not values:
        values = ",".join(str(v) for v in sensitivity_values(trial.distributions[name], trial.params[name]))
    base, seeds = _best_trial_runs(trial, sweep_dir)
    directory = os.path.join(os.path.abspath(sweep_dir), SENSITIVITY_PREFIX + name)
    return [
        *base,
        *(o for o in _overrides(trial.params) if not o.startswith(f"{name}=")),
        f"{name}={values}",
        f"seed={','.join(seeds)}",
        f"hydra.sweep.dir={directory}",
        f"hydra.sweep.subdir=${{{name}}}/seed_${{seed}}",
    ]


def _best_trial_runs(trial, sweep_dir: str) -> tuple[list[str], list[str]]:
    """What a run like one of ``trial``'s needs beside its searched settings (the study's env,
    budget and evaluation, read from its first seed's run; ``resume=auto``), and its seeds."""
    from omegaconf import OmegaConf

    from cbdpi.errors import ConfigError

    record = _record(trial, trial_records(sweep_dir))
    runs = sorted(glob.glob(os.path.join(record["directory"], "seed_*", "config.yaml"))) if record else []
    if not runs:
        raise ConfigError(f"{sweep_dir!r}: the best trial's runs (their config.yaml) are not there")
    run = os.path.dirname(runs[0])
    config = _run_config(run)
    hydra = OmegaConf.load(os.path.join(run, ".hydra", "hydra.yaml")).hydra
    seeds = sorted(record["seeds"], key=int) if record.get("seeds") else [str(config.seed)]
    base = [
        f"env={hydra.runtime.choices.env}",
        *(f"{k}={OmegaConf.select(config, k)}" for k in SENSITIVITY_RUN_SETTINGS),
        "resume=auto",
    ]
    return base, seeds


def fresh_seed_arguments(study, sweep_dir: str, seeds: str) -> list[str]:
    """``train.py -m`` arguments of the best trial on other seeds (``"3,4,5,6,7"``), each run in
    ``<sweep dir>/best_fresh_seeds/seed_<n>``: what the best trial is worth where the search did
    not pick it for its seeds' luck."""
    from cbdpi.errors import ConfigError

    trial = best_trial(study)
    if trial is None:
        raise ConfigError(f"{sweep_dir!r}: no complete trial yet")
    given = [s.strip() for s in seeds.split(",")]
    if not all(s.isdigit() for s in given):
        raise ConfigError(f"--fresh-seeds {seeds!r}: give the seeds as N,N,... (integers >= 0)")
    base, searched = _best_trial_runs(trial, sweep_dir)
    if set(given) & set(searched):
        raise ConfigError(f"--fresh-seeds {seeds!r}: the study ran seeds {','.join(searched)}; fresh ones are others")
    return [
        *base,
        *_overrides(trial.params),
        f"seed={','.join(given)}",
        f"hydra.sweep.dir={os.path.join(os.path.abspath(sweep_dir), FRESH_SEEDS_DIR)}",
        "hydra.sweep.subdir=seed_${seed}",
    ]


def fresh_seed_results(study, sweep_dir: str) -> dict[str, float]:
    """The objective of each finished run of the best trial on fresh seeds (``--fresh-seeds``),
    by seed; runs of other settings (an earlier best trial's) are left out."""
    from omegaconf import OmegaConf

    trial = best_trial(study)
    results = {}
    for run in sorted(glob.glob(os.path.join(sweep_dir, FRESH_SEEDS_DIR, "seed_*"))):
        if trial is None or not os.path.isfile(os.path.join(run, "config.yaml")):
            continue
        config = _run_config(run)
        if all(str(OmegaConf.select(config, k)) == str(v) for k, v in trial.params.items()):
            objective = _finished_objective(run)
            if objective is not None:
                results[str(config.seed)] = objective
    return results


def sensitivity_curves(study, sweep_dir: str) -> dict[str, list[tuple]]:
    """Per setting with a ``sensitivity_<setting>`` sweep: ``(value, mean, lowest, highest)`` of
    the objective over each value's finished seeds, the best trial's own value (from the study)
    among them, in the order of the values. A value some of whose seeds have not finished is left
    out."""
    from omegaconf import OmegaConf

    curves = {}
    folders = sorted(f for f in glob.glob(os.path.join(sweep_dir, SENSITIVITY_PREFIX + "*")) if os.path.isdir(f))
    if not folders:
        return curves
    best = best_trial(study)
    best_seeds = _seeds(best, trial_records(sweep_dir)) if best else None
    for folder in folders:
        name = os.path.basename(folder)[len(SENSITIVITY_PREFIX) :]
        by_value: dict = {}
        for run in sorted(glob.glob(os.path.join(folder, "*", "seed_*"))):
            if not os.path.isfile(os.path.join(run, "config.yaml")):
                continue
            value = OmegaConf.select(_run_config(run), name)
            by_value.setdefault(value, []).append(_finished_objective(run))
        if best_seeds and name in best.params:
            by_value[best.params[name]] = list(best_seeds.values())
        points = [
            (v, sum(objectives) / len(objectives), min(objectives), max(objectives))
            for v, objectives in by_value.items()
            if objectives and None not in objectives
        ]
        curves[name] = sorted(points, key=lambda p: p[0])
    return curves


def _finished_objective(run_dir: str) -> float | None:
    """The objective of a run that finished its budget (summary.json), else None."""
    path = os.path.join(run_dir, "summary.json")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        summary = json.load(f)
    if summary.get("interrupted") or summary.get("error") or summary.get("objective") is None:
        return None
    return summary["objective"]


def sensitivity_top(study, sweep_dir: str, count: int) -> list[list[str]]:
    """The sensitivity sweeps' arguments of the ``count`` settings whose value explains the most
    of the return (the study's importances), automatic values each."""
    report = study_report(study, sweep_dir)
    names = list(report.get("importances", {}).get("return", {}))[:count]
    return [sensitivity_arguments(study, sweep_dir, name) for name in names]


def study_figure(report: dict, path: str):
    """One figure of a study's report (``study_report`` with its ``sensitivity`` curves): its
    trials' return against compute with the Pareto front (each trial's seeds as a range), the
    settings' importances for the return, and each sensitivity curve around the best trial."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    curves = report.get("sensitivity", {})
    panels = 2 + len(curves)
    fig = Figure(figsize=(4.2 * panels, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, panels, squeeze=False)[0]
    ax = axes[0]
    for t in report.get("trials", []):
        seeds = list((t["seeds"] or {}).values()) or [t["return"]]
        ax.errorbar(t.get("gflops", 0), t["return"], yerr=[[t["return"] - min(seeds)], [max(seeds) - t["return"]]],
                    fmt="o", color="0.6", ms=4, lw=0.8)  # fmt: skip
    front = report.get("pareto", [])
    if front:
        ax.plot([p["gflops"] for p in front], [p["return"] for p in front], "o-", color="C3", label="Pareto front")
        ax.legend(loc="lower right", fontsize=8)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # the decades' labels only: minor ones overlap
    ax.set(xlabel="GFLOPs per env step", ylabel="mean evaluation return (AUC)", title="trials: return vs compute")
    importances = report.get("importances", {}).get("return", {})
    top = list(importances.items())[:8][::-1]
    axes[1].barh([k for k, _ in top], [v for _, v in top], color="C0")
    axes[1].set(xlabel="importance for the return", title="what the return depends on")
    axes[1].tick_params(axis="y", labelsize=8)
    for ax, (name, points) in zip(axes[2:], curves.items(), strict=True):
        xs = [_short(str(p[0])) for p in points]
        ax.errorbar(xs, [p[1] for p in points], yerr=[[p[1] - p[2] for p in points], [p[3] - p[1] for p in points]],
                    fmt="o-", color="C2", capsize=3)  # fmt: skip
        ax.set(xlabel=name, ylabel="mean evaluation return (AUC)", title=f"{name} (the rest: best trial)")
    fig.suptitle(f"{report['study']}: {report['complete']} trials, each the mean of its seeds (bars: their range)")
    fig.savefig(path, dpi=90)
    return fig


def _short(value: str) -> str:
    """A setting's value for a table: floats to 3 significant digits."""
    number = _number(value)
    return f"{number:.3g}" if isinstance(number, float) else str(number)


def _spread(item: dict) -> str:
    seeds = list((item.get("seeds") or {}).values())
    values = f"{item['return']:.0f}"
    return f"{values} [{min(seeds):.0f}, {max(seeds):.0f}]" if seeds else values


def study_markdown(report: dict) -> str:
    """A study's tables (pandas): the best trial's settings, the Pareto front, the importances."""
    import pandas as pd

    def seconds(item):
        value = item.get("seconds_per_env_step")
        return None if value is None else round(1000 * value)

    seeds = len(report.get("best", {}).get("seeds") or {}) or "?"
    lines = [
        f"{report['complete']} complete trials, each the mean of {seeds} seeds (their lowest and highest in brackets)."
    ]
    if "best" not in report:
        return lines[0]
    best = report["best"]
    settings = {k: _short(v) for k, v in (o.split("=", 1) for o in best["overrides"])}
    gflops = best.get("gflops")
    rows = {
        "return (AUC)": _spread(best),
        "GFLOPs per env step": None if gflops is None else round(gflops, 3),
        "ms per env step": seconds(best),
    }
    table = pd.DataFrame({"best trial": {**rows, **settings}})
    lines += ["", f"The best trial (number {best['number']}):", "", table.to_markdown()]
    if fresh := report.get("fresh_seeds"):
        values = list(fresh.values())
        lines += [
            "",
            f"The best trial on {len(values)} fresh seeds ({', '.join(sorted(fresh, key=int))}: not the ones it was "
            f"picked on): mean {sum(values) / len(values):.0f} [{min(values):.0f}, {max(values):.0f}].",
        ]
    if report.get("pareto"):
        front = pd.DataFrame(
            [
                {"trial": p["number"], "return (AUC)": _spread(p), "GFLOPs": round(p["gflops"], 3), "ms per env step": seconds(p),
                 **{k.split(".")[-1]: v for k, v in (o.split("=", 1) for o in p["overrides"])
                    if k in ("critics", "replay_buffer.batch_size", "schedule.critic_gradient_steps")}}
                for p in report["pareto"]
            ]
        )  # fmt: skip
        lines += ["", "The Pareto front, cheapest first:", "", front.to_markdown(index=False)]
    importances = pd.DataFrame(report.get("importances", {}))
    if not importances.empty:
        importances = importances.fillna(0).sort_values("return", ascending=False)
        importances.columns = [f"importance for the {c}" for c in importances.columns]
        lines += [
            "",
            "What each setting's value explains (mean decrease in impurity):",
            "",
            importances.round(3).to_markdown(),
        ]
    return "\n".join(lines)


def positive_numbers(values: Sequence) -> bool:
    """Whether every value is a number above 0 (not a bool): one whose ratios to the others mean something."""
    return all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in values)


def _agreement(values: list) -> str:
    """How far apart the studies' best values of one setting are: ``same``, ``N x`` (the largest
    over the smallest, for positive numbers) or ``differ``."""
    if len(set(map(str, values))) == 1:
        return "same"
    if positive_numbers(values):
        return f"{max(values) / min(values):.3g} x"  # 3 digits: gamma's 0.95 and 0.99 are 1.04 x, not 1.0
    return "differ"


def transfer_table(reports: Sequence[dict], facts: dict[str, dict] | None = None):
    """What transfers across envs (pandas): per searched setting, each study's best value and the
    setting's importance rank for the return there (1: explains the most), and how far apart the
    best values are. ``facts``: per study, its env's probe (``cbdpi.rule.env_facts``), which adds
    the settings in the probe's units (``cbdpi.rule.PROBE_UNITS``: rho per reward spread, ...)."""
    import pandas as pd

    from cbdpi.rule import PROBE_UNITS

    rows: dict[str, dict] = {}
    for report in reports:
        best = {k: _number(v) for k, v in (o.split("=", 1) for o in report["best"]["overrides"])}
        ranks = {k: i + 1 for i, k in enumerate(report.get("importances", {}).get("return", {}))}
        for name, value in best.items():
            rows.setdefault(name, {})[report["study"]] = (value, ranks.get(name))
        probe = (facts or {}).get(report["study"], {})
        for unit in PROBE_UNITS:
            if unit.setting in best and probe.get(unit.fact):  # a fact of 0 or none (no time limit) gives no unit
                value = unit.to_unit(best[unit.setting], probe[unit.fact])
                rows.setdefault(unit.name, {})[report["study"]] = (value, ranks.get(unit.setting))
    table = {}
    for name, per_study in rows.items():
        cells = {
            study: f"{_short(str(v))} (#{rank})" if rank else _short(str(v)) for study, (v, rank) in per_study.items()
        }
        cells["best values"] = _agreement([v for v, _ in per_study.values()]) if len(per_study) > 1 else "one study"
        table[name] = cells
    return pd.DataFrame(table).T.fillna("–")  # a setting one study has no value of (not searched, no unit)


def _number(value: str):
    """A setting's value as written in an override: an int, a float or a string (unquoted)."""
    try:
        number = float(value)
    except ValueError:
        return value.strip("'")
    return int(number) if number.is_integer() and "." not in value and "e" not in value else number


def _env_facts(reports: Sequence[dict]) -> dict[str, dict]:
    """Per study named ``cbdpi_<env file>``, the probe's facts of that env (cbdpi.rule)."""
    from cbdpi.agent import compose_config
    from cbdpi.rule import env_facts

    return {r["study"]: env_facts(compose_config([f"env={r['study'].removeprefix('cbdpi_')}"]).env) for r in reports}


def full_report(study, sweep_dir: str) -> dict:
    """``study_report`` with the sensitivity curves, the best trial's fresh seeds and each setting's
    search distribution (Optuna's JSON): what an export saves, what the figure and the tables draw
    and what the rule's procedure (``cbdpi.rule_derivation``) reads, of a sweep directory or an
    export alike."""
    from optuna.distributions import distribution_to_json
    from optuna.trial import TrialState

    distributions = {}
    for t in study.get_trials(deepcopy=False):
        if t.state == TrialState.COMPLETE:
            distributions.update({k: distribution_to_json(d) for k, d in t.distributions.items()})
    return {
        **study_report(study, sweep_dir),
        "sensitivity": sensitivity_curves(study, sweep_dir),
        "fresh_seeds": fresh_seed_results(study, sweep_dir),
        "distributions": distributions,  # each setting's search space: what a restore and the rule's procedure read
    }


def _exported_report(path: str) -> dict | None:
    """The report an export (``--export``: study.json without the study's database) saved, or None."""
    exported = os.path.join(path, EXPORT_FILE)
    if os.path.isfile(exported) and not os.path.isfile(os.path.join(path, STORAGE_FILE)):
        with open(exported) as f:
            return json.load(f)
    return None


def _study_report(path: str) -> dict:
    """A study's full report: an export's, or a sweep directory's study's."""
    saved = _exported_report(path)
    return saved if saved is not None else full_report(load_study(path), path)


def write_document(paths: Sequence[str], path: str) -> None:
    """``path`` (markdown): per study (an export or a sweep directory), its tables
    (``study_markdown``) and its figure, drawn beside ``path`` as ``study_<env>.png``; then the
    transfer table of them all. What ``docs/studies.md`` is, remade by one command."""
    reports = [_study_report(p) for p in paths]
    folder = os.path.dirname(os.path.abspath(path))
    lines = [
        "# Hyper-parameter studies of CBDPI",
        "",
        "Made by `python -m cbdpi.study "
        + " ".join([paths[0], f"--document {path}", *(["--transfer", *paths[1:]] if paths[1:] else [])])
        + "`",
        "from the studies' exports; what they mean: [results](results.md).",
    ]
    for report, source in zip(reports, paths, strict=True):
        env = report["study"].removeprefix("cbdpi_")
        figure = f"study_{env}.png"
        study_figure(report, os.path.join(folder, figure))
        lines += [
            "",
            f"## {env}",
            "",
            f"From `{source}`.",
            "",
            study_markdown(report),
            "",
            f"![{env}: trials, Pareto front, importances and sensitivity]({figure})",
        ]
    if len(reports) > 1:
        from cbdpi.rule_derivation import derive_rule, evidence, rule_markdown  # it reads this module

        facts = _env_facts(reports)
        table = transfer_table(reports, facts)
        lines += [
            "",
            "## What transfers across envs",
            "",
            "Each env's best value (the setting's importance rank for the return there) and how far apart the best values are:",
            "",
            table.to_markdown(),
            "",
            "## What the rule takes from them",
            "",
            "docs/rule.md's procedure (`python -m cbdpi.rule_derivation`), setting by setting:",
            "",
            rule_markdown(derive_rule([evidence(r, facts[r["study"]]) for r in reports])),
        ]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv: Sequence[str] | None = None) -> int:
    from cbdpi.errors import ConfigError

    parser = argparse.ArgumentParser(prog="python -m cbdpi.study", description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="the study's sweep directory (hydra.sweep.dir)")
    parser.add_argument("--study-name", default=None)
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--overrides", action="store_true", help="print only the best trial's overrides")
    what.add_argument("--export", metavar="DIR", help="write DIR/study.json")
    what.add_argument("--restore", metavar="DIR", help="rebuild the sweep directory's study from DIR/study.json")
    what.add_argument(
        "--sensitivity", metavar="NAME=V1,V2", help="print a grid study's arguments around the best trial"
    )
    what.add_argument(
        "--sensitivity-top",
        metavar="K",
        type=int,
        help="print the sensitivity sweeps' arguments of the K most important settings, one line each",
    )
    what.add_argument("--fresh-seeds", metavar="N,N", help="print the arguments of the best trial on other seeds")
    what.add_argument(
        "--figure", metavar="PNG", help="draw the trials, the Pareto front, importances and sensitivities"
    )
    what.add_argument("--markdown", action="store_true", help="print the study's tables as markdown")
    what.add_argument(
        "--document",
        metavar="MD",
        help="write MD: each study's tables and figure (drawn beside MD), and the transfer table",
    )
    parser.add_argument(
        "--transfer",
        nargs="+",
        default=[],
        metavar="STUDY",
        help="more studies (exports or sweep directories): alone, print the table of what transfers "
        "across envs; with --document, the document's other studies",
    )
    args = parser.parse_args(argv)
    try:
        if args.document:
            write_document([args.sweep_dir, *args.transfer], args.document)
            print(f"cbdpi: wrote {args.document}", file=sys.stderr)
            return 0
        if args.transfer:
            reports = [_study_report(p) for p in [args.sweep_dir, *args.transfer]]
            print(transfer_table(reports, _env_facts(reports)).to_markdown())
            return 0
        if args.restore:
            count = restore_study(args.restore, args.sweep_dir)
            print(f"cbdpi: {count} complete trials restored into {args.sweep_dir}", file=sys.stderr)
            return 0
        if (saved := _exported_report(args.sweep_dir)) is not None:
            if args.figure:
                study_figure(saved, args.figure)
            elif args.markdown:
                print(study_markdown(saved))
            else:
                print(json.dumps(saved))
            return 0
        study = load_study(args.sweep_dir, args.study_name)
        if args.export:
            print(f"cbdpi: wrote {export_study(study, args.sweep_dir, args.export)}", file=sys.stderr)
            return 0
        if args.sensitivity:
            print(" ".join(sensitivity_arguments(study, args.sweep_dir, args.sensitivity)))
            return 0
        if args.fresh_seeds:
            print(" ".join(fresh_seed_arguments(study, args.sweep_dir, args.fresh_seeds)))
            return 0
        if args.sensitivity_top:
            for arguments in sensitivity_top(study, args.sweep_dir, args.sensitivity_top):
                print(" ".join(arguments))
            return 0
        if args.figure or args.markdown:
            full = full_report(study, args.sweep_dir)
            if args.figure:
                study_figure(full, args.figure)
            else:
                print(study_markdown(full))
            return 0
        report = study_report(study, args.sweep_dir)
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        return 2
    if args.overrides:
        if "best" not in report:
            print(f"cbdpi: error: {args.sweep_dir!r}: no complete trial yet", file=sys.stderr)
            return 2
        print(" ".join(report["best"]["overrides"]))
    else:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
