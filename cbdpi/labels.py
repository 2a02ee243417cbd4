"""A run's label, what groups its seeds in the analysis: the ``label`` setting where an experiment
file (or the command line) gives one, else ``algo`` followed by the command-line overrides of the
settings that define the experiment (``cbdpi.config.Role.EXPERIMENT``), sorted: ``cbdpi``,
``cbdpi critics=16``, ``sac``. The seed, the run's length and how it is run and watched are left
out by their roles; ``env`` and ``algo`` are named apart (the env is a column of its own, the
algo leads the label). ``train.py`` fills it in before the run starts, so the run's
``config.yaml`` carries it. Free of torch."""

from __future__ import annotations

from collections.abc import Iterable

from cbdpi.config import Role, setting_key, setting_role

NAMED_APART = ("env", "algo")


def is_ignored(override: str) -> bool:
    """Whether an override leaves the label as it is."""
    return setting_key(override) in NAMED_APART or setting_role(override) != Role.EXPERIMENT


def _normalised(override: str) -> str:
    # Hydra writes a multirun job's `x=false` as `x=False`: one setting, one label
    key, sep, value = override.partition("=")
    return f"{key}={value.lower()}" if sep and value in ("True", "False") else override


def run_label(algo: str, overrides: Iterable[str]) -> str:
    """``algo`` followed by the experiment-changing overrides, sorted: ``cbdpi loss.stabilize=false``."""
    return " ".join([algo, *sorted(_normalised(o) for o in overrides if not is_ignored(o))])
