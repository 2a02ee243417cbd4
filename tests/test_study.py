"""cbdpi.study on a stored study with a known answer: the best trial as overrides, the settings'
importances, and a directory that holds no study."""

import json

import optuna
import pytest

from cbdpi import study


@pytest.fixture
def sweep_dir(tmp_path):
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    stored = optuna.create_study(study_name="cbdpi_Pendulum-v1", storage=storage, direction="maximize",
                                 sampler=optuna.samplers.RandomSampler(seed=0))  # fmt: skip
    # the objective depends on loss.alpha only: the best trial is the one with the largest alpha
    stored.optimize(
        lambda t: 100 * t.suggest_float("loss.alpha", 0.05, 1.0) + 0 * t.suggest_categorical("critics", [2, 4]),
        n_trials=12,
    )
    return tmp_path, stored


def test_the_best_trial_as_overrides_and_the_settings_importances(sweep_dir, capsys):
    path, stored = sweep_dir
    assert study.main([str(path)]) == 0
    report = json.loads(capsys.readouterr().out)
    best = max(stored.trials, key=lambda t: t.value)
    assert report["complete"] == 12 and report["best"]["number"] == best.number
    assert report["best"]["overrides"] == [
        f"critics={best.params['critics']}",
        f"loss.alpha={best.params['loss.alpha']}",
    ]
    assert report["importances"]["loss.alpha"] > report["importances"]["critics"]  # the one that matters
    assert study.main([str(path), "--overrides"]) == 0
    assert capsys.readouterr().out.split() == report["best"]["overrides"]


def test_a_directory_without_a_study_is_a_one_line_error(tmp_path, capsys):
    assert study.main([str(tmp_path)]) == 2
    assert (
        capsys.readouterr().err
        == f"cbdpi: error: {str(tmp_path)!r}: no optuna.db there: not a study's sweep directory\n"
    )
