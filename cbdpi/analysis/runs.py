"""Run directories read back: each run's evaluation returns and training episodes, from what
train.py writes (``config.yaml``, ``summary.json``, ``episodes.csv`` and the CSV logger's scalars),
and all of them as one long DataFrame (``long_table``).

Each path is a run directory or a folder searched recursively for them (a Hydra multirun sweep,
the exports under ``docs/runs/``); runs still in flight or stopped are read from their CSV logs.
A run's label is its ``label`` setting (``cbdpi.labels``); for runs from before that setting, the
entry of a ``runs.yaml`` in a folder above it (``docs/runs/runs.yaml``: the label, and the commit
and CPU its files do not record), else ``algo`` plus the command-line overrides that change what
it measures.

Training episodes come from ``episodes.csv`` (one row per episode, how it ended included). Older
runs logged per collector batch the means over the episodes it ended; they are worked back into
episodes (``_batch_episodes``), each with its batch's mean return, and a fall there is a
terminated episode that scored at most the most a fall can (``cbdpi.endings.FALL_RETURN_MAX``):
an approximation, said in the tables.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from omegaconf import OmegaConf

from cbdpi.config import Role, setting_role
from cbdpi.endings import FALL_RETURN_MAX, fall_endings
from cbdpi.episode_log import EPISODES_FILE
from cbdpi.labels import run_label

DEFAULT_TRAIN_WINDOW = 10  # episodes
RUNS_FILE = "runs.yaml"  # what exported runs' own files do not say (label, commit, CPU), by folder
EPISODE_COLUMNS = ["step", "return", "length", "terminated", "ending", "fell"]
# where a run's episodes come from: one row each, or worked back from per-batch means
EXACT, FROM_BATCH_MEANS = "episodes.csv", "per-batch means"
COMMIT_FROM_LOG = "from the experiment log, not recorded by the run"


class NoRunsError(FileNotFoundError):
    """No run directory with evaluation returns was found."""


@dataclass
class RunRecord:
    path: Path
    env: str
    label: str
    seed: int | None
    steps: np.ndarray  # env steps of the deterministic evaluations, increasing
    returns: np.ndarray  # mean deterministic return at those steps
    seconds: float | None  # wall time from summary.json (None: run not finished)
    updates: int | None = None  # updates done, from summary.json (None: run not finished)
    # the commit the run's code came from: summary.json's, else its train.log's newest start
    # line, else runs.yaml's (``commit_note`` then says so)
    commit: str | None = None
    commit_note: str = ""
    cpu: str = ""  # the machine it ran on, where runs.yaml says
    # one row per training episode (EPISODE_COLUMNS); ``fell`` NaN where not known
    episodes: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=EPISODE_COLUMNS))
    episodes_source: str = ""  # EXACT, FROM_BATCH_MEANS or "" (none logged)
    # the env steps the run has reached: summary.json's, or, for a run stopped or still in
    # flight, its last logged step or the frames it last stopped at, whichever is further (None:
    # unknown, no limit)
    frames: float | None = None
    # a digest of what the run measures: its settings that define the experiment (``_setting``)
    setting: str = ""
    # gradient steps of each critic per update: 1 for the peers, Algorithm 1's
    # ``schedule.critic_gradient_steps`` for CBDPI
    critic_steps_per_update: int = 1

    @property
    def falls_known(self) -> bool:
        return bool(len(self.episodes)) and bool(self.episodes["fell"].notna().any())

    def smoothed_train(self, window: int = DEFAULT_TRAIN_WINDOW) -> tuple[np.ndarray, np.ndarray]:
        """(env steps, returns): the mean of each run of ``window`` consecutive training episodes,
        at the step the last of them ended; full windows only, so one lucky early episode cannot
        make the curve cross a threshold."""
        means = self.episodes["return"].astype(float).rolling(window, min_periods=window).mean()
        kept = means.notna().to_numpy()
        return self.episodes["step"].to_numpy(dtype=float)[kept], means.to_numpy()[kept]

    def smoothed_train_at(self, step: float, window: int = DEFAULT_TRAIN_WINDOW) -> float | None:
        """The smoothed training return at ``step`` (the last full window ended by then); None
        before the first full window or past the steps the run has reached."""
        if self.frames is not None and step > self.frames:
            return None
        steps, values = self.smoothed_train(window)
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


def long_table(runs: Sequence[RunRecord]) -> pd.DataFrame:
    """Every run's evaluations and training episodes as one long DataFrame: a row per evaluation
    (``kind`` "eval") and per training episode (``kind`` "episode", numbered by ``episode``), with
    the run's env, label, seed and path."""
    frames = []
    for run in runs:
        who = {"env": run.env, "label": run.label, "seed": run.seed, "run": str(run.path)}
        frames.append(pd.DataFrame({**who, "kind": "eval", "step": run.steps, "return": run.returns}))
        if len(run.episodes):
            episodes = run.episodes.assign(**who, kind="episode", episode=np.arange(1, len(run.episodes) + 1))
            frames.append(episodes)
    columns = ["env", "label", "seed", "run", "kind", "episode", *EPISODE_COLUMNS]
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)
    return table.reindex(columns=columns)


def _warn(message: str) -> None:
    print(f"cbdpi: warning: {message}", file=sys.stderr)


def _setting(cfg) -> str:
    """``RunRecord.setting`` of a config: a digest of its settings that define the experiment
    (``Role.EXPERIMENT``) but the algo and the env's name, which are columns of their own. Two
    runs of one seed that differ in anything else are two runs, whatever their labels say (a
    setting given in an experiment file is not an override). Runs of one configuration at two
    commits whose schemas differ (a setting added since) differ too."""
    data = _experiment_settings(OmegaConf.to_container(cfg, resolve=False))
    try:
        text = json.dumps(data, sort_keys=True, default=str)
    except TypeError:  # keys of mixed types cannot be sorted: their order as written
        text = repr(data)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _experiment_settings(node, prefix: str = ""):
    if not isinstance(node, dict):
        return node
    kept = {}
    for key, value in node.items():
        path = f"{prefix}{key}"
        if path in ("algo", "env.name") or setting_role(path) != Role.EXPERIMENT:
            continue
        kept[key] = _experiment_settings(value, path + ".")
    return kept


def _find_run_dirs(path: Path) -> list[Path]:
    if (path / "summary.json").is_file():
        return [path]
    found = {p.parent for p in path.rglob("summary.json")}
    # runs still in progress (or killed): no summary.json yet, but an eval CSV log
    found |= {p.parents[3] for p in path.rglob("scalars/eval/return.csv") if (p.parents[3] / "config.yaml").is_file()}
    return sorted(found)


def _log_dirs(run_dir: Path, cfg) -> list[Path]:
    """Where the run's logs may be: ``<run dir>/<logger.exp_name>``, else any folder holding scalars."""
    exp_name = OmegaConf.select(cfg, "logger.exp_name", default=None)
    dirs = [run_dir / exp_name] if exp_name else []
    return (
        dirs
        + sorted(p.parent for p in run_dir.glob(f"*/{EPISODES_FILE}"))
        + sorted(p.parent for p in run_dir.glob("*/scalars"))
    )


def _csv_log(run_dir: Path, cfg, name: str) -> list[tuple[float, float]]:
    """``(step, value)`` rows of the CSV logger's ``scalars/<name>.csv`` ([] if absent)."""
    for log_dir in _log_dirs(run_dir, cfg):
        csv_path = log_dir / f"scalars/{name}.csv"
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


def _training_episodes(run_dir: Path, cfg, env: str) -> tuple[pd.DataFrame, str]:
    """The run's training episodes (EPISODE_COLUMNS) and where they come from."""
    for log_dir in _log_dirs(run_dir, cfg):
        path = log_dir / EPISODES_FILE
        if path.is_file():
            table = pd.read_csv(path)
            table["fell"] = table["ending"].isin(fall_endings(env)).astype(float) if fall_endings(env) else np.nan
            return table.sort_values("step", kind="stable").reset_index(drop=True)[EPISODE_COLUMNS], EXACT
    table = _batch_episodes(run_dir, cfg)
    if table.empty:
        return pd.DataFrame(columns=EPISODE_COLUMNS), ""
    if env in FALL_RETURN_MAX:
        table["fell"] = ((table["terminated"] == 1) & (table["return"] <= FALL_RETURN_MAX[env])).astype(float)
        table.loc[table["terminated"].isna(), "fell"] = np.nan
    return table.reindex(columns=EPISODE_COLUMNS), FROM_BATCH_MEANS


def _batch_episodes(run_dir: Path, cfg) -> pd.DataFrame:
    """Episodes worked back from logs that hold, per collector batch, the means over the episodes
    it ended (``train/episode_return``, ``train/episode_terminated``, ``train/episode_length``)
    and their number (``train/episodes_ended``, from later logs): a row stands for that many
    episodes, each with the batch's mean return, as many of them terminated as its share says.
    Logs without the number: the least number that makes the share and the mean length whole
    (0.5 or a mean length of 819.5: two episodes). Logs without the share: derived from the end
    steps where one env collects one frame a batch (``_derived_terminations``)."""
    returns = sorted(_csv_log(run_dir, cfg, "train/episode_return"))
    if not returns:
        return pd.DataFrame(columns=["step", "return", "terminated"])
    logged = dict(_csv_log(run_dir, cfg, "train/episode_terminated"))
    if not logged:
        table = pd.DataFrame(returns, columns=["step", "return"])
        table["terminated"] = _derived_terminations(cfg, table["step"].to_numpy())
        return table
    counts = dict(_csv_log(run_dir, cfg, "train/episodes_ended"))
    lengths = dict(_csv_log(run_dir, cfg, "train/episode_length"))
    most = max(1, int(OmegaConf.select(cfg, "collector.frames_per_batch", default=None) or 1))
    rows = []
    for step, value in returns:
        share = logged.get(step)
        if share is None:  # a return without its share: one episode, how it ended unknown
            rows.append((step, value, np.nan))
            continue
        if step in counts:
            count = int(counts[step])
        else:
            means = (share, lengths.get(step, 1.0))
            count = math.lcm(*(Fraction(mean).limit_denominator(most).denominator for mean in means))
        ended = round(share * count)
        rows += [(step, value, 1.0)] * ended + [(step, value, 0.0)] * (count - ended)
    return pd.DataFrame(rows, columns=["step", "return", "terminated"])


def _derived_terminations(cfg, ends: np.ndarray) -> np.ndarray:
    """For runs that did not log ``train/episode_terminated``, whether the env ended each episode,
    derived from the episodes' end steps: with one env and one frame per collected batch,
    consecutive end steps differ by an episode's length, and an episode shorter than the time
    limit was ended by the env (NaN: not derivable)."""
    one_by_one = all(
        OmegaConf.select(cfg, key, default=None) == 1
        for key in ("env.num_envs", "collector.frames_per_batch", "collector.num_collectors")
    )
    limit = _time_limit(cfg) if one_by_one and len(ends) else None
    if limit is None:
        return np.full(len(ends), np.nan)
    return (np.diff(np.concatenate([[0.0], ends])) < limit).astype(float)


SHARED_BELOW = 0.9  # a core share below this: the run's threads waited for a core (summary.json's machine)


def _machine(summary: dict) -> str:
    """The CPU a run's summary names, and whether its core was shared ("" where it names none)."""
    machine = summary.get("machine") or {}
    if not machine.get("cpu"):
        return ""
    share = machine.get("core_share")
    how = "" if share is None else ", shared" if share < SHARED_BELOW else ", own core"
    return f"{machine['cpu']}{how}"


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


def folder_notes(run_dir: Path) -> dict:
    """The ``runs.yaml`` entry of a run's folder (the one holding its seeds), from the nearest
    folder above it that has a ``runs.yaml``: ``{label, commit, cpu}``, each optional."""
    folder = run_dir.resolve().parent
    for above in [folder, *folder.parents]:
        notes = above / RUNS_FILE
        if notes.is_file():
            entries = (yaml.safe_load(notes.read_text()) or {}).get("folders") or {}
            key = str(folder.relative_to(above)) if folder != above else "."
            return entries.get(key) or {}
    return {}


def load_run(run_dir: str | Path) -> RunRecord | None:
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
    algo = str(OmegaConf.select(cfg, "algo", default=None) or "cbdpi")  # runs from before the algo switch
    env = str(OmegaConf.select(cfg, "env.name", default="unknown"))
    notes = folder_notes(run_dir)
    commit, note = _commit(run_dir, summary), ""
    if commit is None and notes.get("commit"):
        commit, note = str(notes["commit"]), COMMIT_FROM_LOG
    steps, returns = zip(*pairs)
    episodes, source = _training_episodes(run_dir, cfg, env)
    last_episode = [float(episodes["step"].iloc[-1])] if len(episodes) else []
    return RunRecord(
        path=run_dir,
        env=env,
        label=OmegaConf.select(cfg, "label", default=None) or notes.get("label") or run_label(algo, overrides),
        seed=OmegaConf.select(cfg, "seed", default=None),
        steps=np.asarray(steps, dtype=float),
        returns=np.asarray(returns, dtype=float),
        seconds=summary.get("seconds"),
        updates=summary.get("updates"),
        commit=commit,
        commit_note=note,
        cpu=str(notes.get("cpu") or _machine(summary)),
        episodes=episodes,
        episodes_source=source,
        setting=_setting(cfg),
        critic_steps_per_update=int(OmegaConf.select(cfg, "schedule.critic_gradient_steps", default=None) or 1)
        if algo == "cbdpi"
        else 1,
        # a stopped run reached at least the frames it stopped at, past its last logged episode
        frames=summary.get("frames", max([steps[-1], stopped_at, *last_episode])),
    )


def load_runs(paths: Sequence[str | Path]) -> list[RunRecord]:
    """Every run under ``paths`` (run directories or folders holding them, searched recursively).
    One seed of one setting counts once: where two directories hold it (a run and its exported
    copy), the one that reached more env steps is kept, with a warning line.

    Raises ``NoRunsError`` when none has evaluation returns."""
    runs: dict[tuple, RunRecord] = {}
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


def _told_apart(runs: list[RunRecord]) -> list[RunRecord]:
    """Runs whose label is shared by several settings (e.g. an experiment file's, which the
    command line does not show) get their setting's folder name in the label: ``cbdpi
    (cbdpi_tuned)``; where settings and folder names do not match one to one, the setting's digest."""
    by_label: dict[tuple[str, str], list[RunRecord]] = {}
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
