"""The two pieces of Hydra that ``train.py``'s command-line check needs and Hydra does not make
public: the flags of ``@hydra.main``'s command line (its own parser) and the basic sweeper's
split of a sweep into its jobs. Used as Hydra has them, not copied;
``tests/test_adapters.py::test_hydras_flags_and_sweep_split_read_as_train_py_needs`` fails when Hydra
changes either."""

from __future__ import annotations

import argparse


def parse_flags(argv: list[str]) -> argparse.Namespace:
    """``train.py``'s command line as ``@hydra.main`` reads it (flags it does not know are left
    for Hydra to refuse)."""
    from hydra._internal.utils import get_args_parser

    args, _ = get_args_parser().parse_known_args(argv)
    return args


def sweep_jobs(overrides: list) -> list[list[str]]:
    """Each job's overrides of a basic sweep (parsed ``Override``s): the cross product of the sweep
    overrides' values (``critics=1,2 seed=0,1``: four jobs), as Hydra's basic sweeper forms them."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    return [job for batch in BasicSweeper.split_arguments(overrides, None) for job in batch]
