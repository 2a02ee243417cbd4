"""A run's label, what groups its seeds in the analysis: the ``label`` setting where an experiment
file (or the command line) gives one, else ``algo`` followed by the command-line overrides that
change what the run measures, sorted (not the seed, Hydra, logging, threads, compile, checkpoint
or run-length settings): ``cbdpi``, ``cbdpi critics=16``, ``sac``. ``train.py`` fills it in before
the run starts, so the run's ``config.yaml`` carries it. Free of torch."""

from __future__ import annotations

from collections.abc import Iterable

# override keys (or key prefixes, ending in "." or "/") that do not change what a run measures
IGNORED_OVERRIDES = (
    "seed",
    "env",
    "algo",
    "label",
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


def is_ignored(override: str) -> bool:
    key = override.split("=", 1)[0].lstrip("+~")
    return any(key == ig or (ig.endswith((".", "/")) and key.startswith(ig)) for ig in IGNORED_OVERRIDES)


def _normalised(override: str) -> str:
    # Hydra writes a multirun job's `x=false` as `x=False`: one setting, one label
    key, sep, value = override.partition("=")
    return f"{key}={value.lower()}" if sep and value in ("True", "False") else override


def run_label(algo: str, overrides: Iterable[str]) -> str:
    """``algo`` followed by the experiment-changing overrides, sorted: ``cbdpi loss.stabilize=false``."""
    return " ".join([algo, *sorted(_normalised(o) for o in overrides if not is_ignored(o))])
