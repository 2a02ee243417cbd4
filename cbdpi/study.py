"""What a stored Optuna study found: its best trial as ``train.py`` overrides, each setting's
importance (Optuna's mean-decrease-in-impurity evaluator), and every trial, read from the study's SQLite file.

    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1             # one JSON line
    python -m cbdpi.study multirun/search_cbdpi_Pendulum-v1 --overrides # the best trial's overrides

The second form is what a fresh-seed check of the best trial runs with (docs/running.md):

    python train.py -m $(python -m cbdpi.study <sweep dir> --overrides) env=Pendulum-v1 seed=1,2,3,4,5 ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

STORAGE_FILE = "optuna.db"  # conf/search/: the study lives in its sweep directory


def load_study(sweep_dir: str, study_name: str | None = None):
    """The study stored in ``<sweep_dir>/optuna.db`` (the only one there, unless ``study_name``)."""
    import optuna

    from cbdpi.errors import ConfigError

    path = os.path.join(sweep_dir, STORAGE_FILE)
    if not os.path.isfile(path):
        raise ConfigError(f"{sweep_dir!r}: no {STORAGE_FILE} there: not a study's sweep directory")
    storage = f"sqlite:///{os.path.abspath(path)}"
    names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
    if study_name is None and len(names) != 1:
        raise ConfigError(f"{sweep_dir!r}: holds the studies {names}: name one with --study-name")
    return optuna.load_study(study_name=study_name or names[0], storage=storage)


def _override(key: str, value) -> str:
    return f"{key}={value!r}" if isinstance(value, str) else f"{key}={value}"


def study_report(study) -> dict:
    """The best trial (number, objective, overrides), the importances (where two or more trials
    are complete) and every complete trial's objective and settings."""
    import optuna
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not complete:
        return {"study": study.study_name, "complete": 0}
    best = (
        max(complete, key=lambda t: t.value)
        if study.direction.name == "MAXIMIZE"
        else min(complete, key=lambda t: t.value)
    )
    # mean decrease in impurity of a random forest on the trials: Optuna's evaluator that runs with
    # current scikit-learn (optuna 2.10's fANOVA does not); seeded, so a report is reproducible
    evaluator = optuna.importance.MeanDecreaseImpurityImportanceEvaluator(seed=0)
    importances = optuna.importance.get_param_importances(study, evaluator=evaluator) if len(complete) >= 2 else {}
    return {
        "study": study.study_name,
        "complete": len(complete),
        "best": {
            "number": best.number,
            "value": best.value,
            "overrides": [_override(k, v) for k, v in best.params.items()],
        },
        "importances": {name: round(value, 3) for name, value in importances.items()},
        "trials": [{"number": t.number, "value": t.value, **t.params} for t in complete],
    }


def main(argv: Sequence[str] | None = None) -> int:
    from cbdpi.errors import ConfigError

    parser = argparse.ArgumentParser(prog="python -m cbdpi.study", description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="the study's sweep directory (hydra.sweep.dir)")
    parser.add_argument("--study-name", default=None)
    parser.add_argument("--overrides", action="store_true", help="print only the best trial's overrides")
    args = parser.parse_args(argv)
    try:
        report = study_report(load_study(args.sweep_dir, args.study_name))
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
