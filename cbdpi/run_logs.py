"""Run directories read back: each run's evaluation returns, training episodes and how they
ended, from what train.py writes (``config.yaml``, ``summary.json``, the CSV logger's scalars).

Each path is a run directory or a folder searched recursively for them (a Hydra multirun sweep,
the exports under ``docs/runs/``); runs still in flight or stopped are read from their CSV logs. A
run is labelled by its ``algo`` plus the command-line overrides that change the experiment (not
the seed, Hydra, logging, threads, compile, checkpoint or run-length settings), so the seeds of
one setting group together: ``cbdpi``, ``cbdpi critics=16``, ``sac``. ``cbdpi.analysis`` makes
the statistics, tables and figures of them."""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from fractions import Fraction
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
    updates: int | None = None  # updates done, from summary.json (None: run not finished)
    # the commit the run's code came from: summary.json's, else its train.log's newest start line
    commit: str | None = None
    # (env step, return) of every training episode, from the CSV log (empty: not logged as CSV)
    train_episodes: tuple[tuple[float, float], ...] = ()
    # the env steps the run has reached: summary.json's, or, for a run stopped or still in
    # flight, its last logged step or the frames it last stopped at, whichever is further (None:
    # unknown, no limit)
    frames: float | None = None
    # (env step, 1.0 or 0.0) of every training episode: ended by the env rather than by its time
    # limit (empty: neither logged nor derivable, see ``_training_episodes``)
    train_terminated: tuple[tuple[float, float], ...] = ()
    # a digest of what the run measures: its config without the keys IGNORED_OVERRIDES names
    setting: str = ""
    # gradient steps of each critic per update: 1 for the peers, Algorithm 1's
    # ``schedule.critic_gradient_steps`` for CBDPI
    critic_steps_per_update: int = 1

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
    print(f"cbdpi: warning: {message}", file=sys.stderr)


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


# what a run's digest leaves out: what IGNORED_OVERRIDES names, but of the env only its name (the
# run's ``env`` field): an experiment file's env settings (``env.kwargs``, limits) are the setting
SETTING_IGNORES = tuple(key for key in IGNORED_OVERRIDES if key != "env") + ("env.name",)


def _setting(cfg) -> str:
    """``Run.setting`` of a config: two runs of one seed that differ in anything else are two runs,
    whatever their labels say (a setting given in an experiment file is not an override). Runs of
    one configuration at two commits whose schemas differ (a setting added since) differ too."""
    data = OmegaConf.to_container(cfg, resolve=False)
    for key in SETTING_IGNORES:
        *parents, leaf = key.rstrip("./").split(".")
        node = data
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(leaf, None)
    try:
        text = json.dumps(data, sort_keys=True, default=str)
    except TypeError:  # keys of mixed types cannot be sorted: their order as written
        text = repr(data)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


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


def _training_episodes(run_dir: Path, cfg) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
    """``(episodes, terminated)``: per training episode, ``(end step, return)`` and ``(end step,
    1.0 if the env ended it else 0.0)``. train.py logs the means over the episodes one collector
    batch ended, and their number (``train/episodes_ended``); such a row stands here for that many
    episodes, each with the batch's mean return, as many of them ended by the env as its share
    says. Logs without the number: the least number that makes the share and the mean length
    whole (0.5 or a mean length of 819.5: two episodes); a batch whose episodes all ended the same
    way, with a whole mean length, counts as one there."""
    returns = sorted(_csv_log(run_dir, cfg, "train/episode_return"))
    logged = dict(_csv_log(run_dir, cfg, "train/episode_terminated"))
    if not logged:
        return tuple(returns), _derived_terminations(cfg, returns)
    counts = dict(_csv_log(run_dir, cfg, "train/episodes_ended"))
    lengths = dict(_csv_log(run_dir, cfg, "train/episode_length"))
    most = max(1, int(OmegaConf.select(cfg, "collector.frames_per_batch", default=None) or 1))
    episodes, terminated = [], []
    for step, value in returns:
        share = logged.get(step)
        if share is None:  # a return without its share: one episode, how it ended unknown
            episodes.append((step, value))
            continue
        if step in counts:
            count = int(counts[step])
        else:
            means = (share, lengths.get(step, 1.0))
            count = math.lcm(*(Fraction(mean).limit_denominator(most).denominator for mean in means))
        ended = round(share * count)
        episodes += [(step, value)] * count
        terminated += [(step, 1.0)] * ended + [(step, 0.0)] * (count - ended)
    return tuple(episodes), tuple(terminated)


def _derived_terminations(cfg, train_episodes) -> tuple[tuple[float, float], ...]:
    """For runs that did not log ``train/episode_terminated``, whether the env ended each episode,
    derived from the episodes' end steps: with one env and one frame per collected batch,
    consecutive end steps differ by an episode's length, and an episode shorter than the time
    limit was ended by the env (empty: not derivable)."""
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


def _commit(run_dir: Path, summary: dict) -> str | None:
    """The commit the run's code came from: summary.json's ``code_version``, else the newest
    starting line of its train.log (``... code <sha>``), shortened to 7 digits."""
    version = summary.get("code_version")
    log = run_dir / "train.log"
    if not version and log.is_file():
        found = re.findall(r" code ([0-9a-f]{7,40}(?:\+dirty)?)", log.read_text())
        version = found[-1] if found else None
    return version[:7] + ("+dirty" if version.endswith("+dirty") else "") if version else None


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
    stopped_at = 0
    if summary.get("interrupted"):  # stopped, maybe resumed since: its CSV logs are the newer record
        stopped_at, summary = summary.get("frames") or 0, {}
    pairs = sorted(_eval_returns(run_dir, summary, cfg))
    if not pairs:
        _warn(f"{run_dir}: no evaluation returns, skipped")
        return None
    overrides_path = run_dir / ".hydra" / "overrides.yaml"
    overrides = (yaml.safe_load(overrides_path.read_text()) or []) if overrides_path.is_file() else []
    algo = OmegaConf.select(cfg, "algo", default=None) or "cbdpi"  # runs from before the algo switch
    steps, returns = zip(*pairs)
    train_episodes, train_terminated = _training_episodes(run_dir, cfg)
    return Run(
        path=run_dir,
        env=str(OmegaConf.select(cfg, "env.name", default="unknown")),
        label=run_label(str(algo), overrides),
        seed=OmegaConf.select(cfg, "seed", default=None),
        steps=np.asarray(steps, dtype=float),
        returns=np.asarray(returns, dtype=float),
        seconds=summary.get("seconds"),
        updates=summary.get("updates"),
        commit=_commit(run_dir, summary),
        train_episodes=train_episodes,
        train_terminated=train_terminated,
        setting=_setting(cfg),
        critic_steps_per_update=int(OmegaConf.select(cfg, "schedule.critic_gradient_steps", default=None) or 1)
        if str(algo) == "cbdpi"
        else 1,
        # a stopped run reached at least the frames it stopped at, past its last logged episode
        frames=summary.get("frames", max([steps[-1], stopped_at, *(step for step, _ in train_episodes[-1:])])),
    )


def load_runs(paths: Sequence[str | Path]) -> list[Run]:
    """Every run under ``paths`` (run directories or folders holding them, searched recursively).
    One seed of one setting counts once: where two directories hold it (a run and its exported
    copy), the one that reached more env steps is kept, with a warning line.

    Raises ``NoRunsError`` when none has evaluation returns."""
    runs: dict[tuple, Run] = {}
    seen = set()
    for path in map(Path, paths):
        if not path.exists():
            _warn(f"{path}: does not exist, skipped")
            continue
        for run_dir in _find_run_dirs(path):
            if run_dir.resolve() in seen:
                continue
            seen.add(run_dir.resolve())
            run = load_run(run_dir)
            if run is None:
                continue
            key = (run.env, run.label, run.setting, run.seed if run.seed is not None else str(run.path))
            kept = runs.get(key)
            if kept is not None:
                longer, shorter = (run, kept) if (run.frames or 0) > (kept.frames or 0) else (kept, run)
                _warn(f"{shorter.path}: the same run as {longer.path}, which went as far or further; skipped")
                run = longer
            runs[key] = run
    if not runs:
        raise NoRunsError(f"no run directory with evaluation returns found under {', '.join(map(str, paths))}")
    return _told_apart(list(runs.values()))


def _told_apart(runs: list[Run]) -> list[Run]:
    """Runs whose label is shared by several settings (e.g. an experiment file's, which the
    command line does not show) get their setting's folder name in the label: ``cbdpi
    (cbdpi_tuned)``; where settings and folder names do not match one to one, the setting's digest."""
    by_label: dict[tuple[str, str], list[Run]] = {}
    for run in runs:
        by_label.setdefault((run.env, run.label), []).append(run)
    for group in by_label.values():
        if len({run.setting for run in group}) == 1:
            continue
        pairs = {(run.setting, run.path.parent.name) for run in group}
        one_to_one = len(pairs) == len({s for s, _ in pairs}) == len({f for _, f in pairs})
        for run in group:
            run.label = f"{run.label} ({run.path.parent.name if one_to_one else run.setting})"
    return runs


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


def parse_names(values: Iterable[str], envs: Iterable[str]) -> dict[tuple[str | None, str], str]:
    """``["LABEL=NAME", "ENV:LABEL=NAME"]`` -> ``{(None, LABEL): NAME, (ENV, LABEL): NAME}``.

    Labels hold "=" themselves (overrides), so the name is what follows the last one; a label is
    scoped to an env only where it starts with one of ``envs`` and a colon.
    """
    names = {}
    for value in values:
        label, sep, name = value.rpartition("=")
        if not sep or not label:
            continue  # counted as missing by the caller
        env = next((env for env in envs if label.startswith(f"{env}:")), None)
        names[(env, label[len(env) + 1 :] if env else label)] = name
    return names


def parse_steps(value: str) -> tuple[str | None, list[int]]:
    """``5000,10000`` (every env) or ``ENV=5000,10000`` -> ``(env or None, steps)``."""
    env, sep, numbers = value.rpartition("=")
    try:
        return (env if sep else None), [int(float(s)) for s in numbers.split(",") if s]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--steps {value!r}: expected comma-separated step counts, optionally after ENV="
        ) from None
