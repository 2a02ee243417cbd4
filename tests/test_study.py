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
    importances = report["importances"]["return"]
    assert importances["loss.alpha"] > importances["critics"]  # the one that matters
    assert study.main([str(path), "--overrides"]) == 0
    assert capsys.readouterr().out.split() == report["best"]["overrides"]


def test_a_directory_without_a_study_is_a_one_line_error(tmp_path, capsys):
    assert study.main([str(tmp_path)]) == 2
    assert (
        capsys.readouterr().err
        == f"cbdpi: error: {str(tmp_path)!r}: no optuna.db there: not a study's sweep directory\n"
    )


def _write_run_config(run, *, seed, alpha, critics, total_frames=100):
    """A run's config.yaml and .hydra/hydra.yaml, with what a sensitivity sweep reads of them."""
    (run / "config.yaml").write_text(
        f"seed: {seed}\ncritics: {critics}\nthreads: 1\nloss: {{alpha: {alpha}}}\n"
        f"collector: {{total_frames: {total_frames}}}\neval: {{interval: 50, episodes: 2}}\ncheckpoint: {{interval: 0}}\n"
    )
    (run / ".hydra" / "hydra.yaml").write_text("hydra:\n  runtime:\n    choices: {env: Pendulum-v1}\n")


@pytest.fixture
def two_objective_sweep(tmp_path):
    """A study of return against compute with a known answer: the return grows with loss.alpha
    only, the cost with critics only; each trial's trial.json holds two seeds' values."""
    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    stored = optuna.create_study(study_name="cbdpi_Pendulum-v1", storage=storage, directions=["maximize", "minimize"],
                                 sampler=optuna.samplers.RandomSampler(seed=0))  # fmt: skip

    def objective(t):
        alpha, critics = t.suggest_float("loss.alpha", 0.05, 1.0), t.suggest_categorical("critics", [1, 2, 4, 8])
        folder = tmp_path / f"trial_{t.number}"
        folder.mkdir()
        seeds = {"0": 100 * alpha - 1, "1": 100 * alpha + 1}  # mean: 100 alpha
        overrides = [f"loss.alpha={alpha}", f"critics={critics}", "env=Pendulum-v1"]
        (folder / "trial.json").write_text(json.dumps({"overrides": overrides, "seeds": seeds}))
        for seed, seconds in (("0", 2.0 * critics), ("1", 4.0 * critics)):  # each seed's run, 100 frames
            run = folder / f"seed_{seed}"
            (run / ".hydra").mkdir(parents=True)
            (run / "summary.json").write_text(json.dumps({"seconds": seconds, "frames": 100}))
            _write_run_config(run, seed=int(seed), alpha=alpha, critics=critics)
        return 100 * alpha, 0.5 * critics

    stored.optimize(objective, n_trials=16)
    return tmp_path, stored


def test_a_two_objective_study_reports_its_pareto_front_importances_and_seeds(two_objective_sweep, capsys):
    path, stored = two_objective_sweep
    assert study.main([str(path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["directions"] == ["maximize", "minimize"] and report["complete"] == 16
    trials = stored.trials
    # the front by hand: no other trial has at least the return at most the cost, one of them strictly
    front = [
        t.number
        for t in trials
        if not any(o.values[0] >= t.values[0] and o.values[1] <= t.values[1] and o.values != t.values for o in trials)
    ]
    assert sorted(p["number"] for p in report["pareto"]) == sorted(front)
    assert [p["gflops"] for p in report["pareto"]] == sorted(p["gflops"] for p in report["pareto"])
    best = max(trials, key=lambda t: t.values[0])
    assert report["best"]["number"] == best.number and report["best"]["return"] == best.values[0]
    alpha = best.params["loss.alpha"]
    assert report["best"]["seeds"] == {"0": 100 * alpha - 1, "1": 100 * alpha + 1}
    assert report["best"]["seconds_per_env_step"] == pytest.approx(3.0 * best.params["critics"] / 100)
    assert report["importances"]["return"]["loss.alpha"] > report["importances"]["return"]["critics"]
    assert report["importances"]["gflops"]["critics"] > report["importances"]["gflops"]["loss.alpha"]


def test_an_exported_study_restores_into_a_new_directory_and_reports_the_same(two_objective_sweep, tmp_path, capsys):
    path, stored = two_objective_sweep
    export, fresh = tmp_path / "export", tmp_path / "fresh"
    assert study.main([str(path), "--export", str(export)]) == 0
    assert study.main([str(fresh), "--restore", str(export)]) == 0
    capsys.readouterr()
    restored = study.load_study(str(fresh))
    assert sorted((t.params["critics"], t.params["loss.alpha"], tuple(t.values)) for t in restored.trials) == sorted(
        (t.params["critics"], t.params["loss.alpha"], tuple(t.values)) for t in stored.trials
    )
    original, again = study.study_report(stored, str(path)), study.study_report(restored, str(fresh))
    assert again["best"]["overrides"] == original["best"]["overrides"]
    assert again["best"]["seeds"] == original["best"]["seeds"]  # the trials' files came back too
    assert [p["overrides"] for p in again["pareto"]] == [p["overrides"] for p in original["pareto"]]
    # a second restore would mix two studies in one file
    assert study.main([str(fresh), "--restore", str(export)]) == 2
    assert capsys.readouterr().err == (
        f"cbdpi: error: {str(fresh)!r}: already holds optuna.db: restore into a directory without a study\n"
    )


def _seed_result(folder, value, status=None):
    from hydra.core.utils import JobReturn, JobStatus
    from omegaconf import OmegaConf

    folder.mkdir(parents=True, exist_ok=True)
    ret = JobReturn(
        overrides=["critics=2"], hydra_cfg=OmegaConf.create({"hydra": {"runtime": {"output_dir": str(folder)}}})
    )
    ret.status, ret.return_value = status or JobStatus.COMPLETED, value
    return ret


def test_a_trial_scores_the_mean_of_its_seeds_and_fails_with_any_of_them(tmp_path):
    from hydra.core.utils import JobStatus

    from hydra_plugins.cbdpi_study import trial_return

    trial = tmp_path / "trial_a"
    seeds = [_seed_result(trial / f"seed_{s}", v) for s, v in ((0, -300.0), (1, -100.0), (2, -500.0))]
    result = trial_return(seeds, ("critics=2",), [0, 1, 2], objectives=1)
    assert result.status == JobStatus.COMPLETED and result.return_value == -300.0
    record = json.loads((trial / "trial.json").read_text())
    assert record["seeds"] == {"0": -300.0, "1": -100.0, "2": -500.0} and record["objective"] == -300.0

    diverged = RuntimeError("non-finite loss")
    seeds[1] = _seed_result(trial / "seed_1", diverged, JobStatus.FAILED)
    failed = trial_return(seeds, ("critics=2",), [0, 1, 2], objectives=1)
    assert failed.status == JobStatus.FAILED
    with pytest.raises(RuntimeError, match="non-finite loss"):
        _ = failed.return_value
    seeds[1] = _seed_result(trial / "seed_1", None)  # a run that evaluated nothing has no objective
    assert trial_return(seeds, ("critics=2",), [0, 1, 2], objectives=1).status == JobStatus.FAILED


def test_a_sensitivity_sweep_varies_one_setting_around_the_best_trial_and_draws_its_curve(
    two_objective_sweep, tmp_path, capsys
):
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from matplotlib.image import imread

    from cbdpi.agent import compose_config
    from cbdpi.hydra_internals import sweep_jobs

    path, stored = two_objective_sweep
    best = max(stored.trials, key=lambda t: t.values[0])
    alpha = best.params["loss.alpha"]
    assert study.main([str(path), "--sensitivity", "critics=1,2,4"]) == 0
    arguments = capsys.readouterr().out.split()
    assert arguments == [
        "env=Pendulum-v1",  # the study's env, budget and evaluation, read from the best trial's run
        "collector.total_frames=100",
        "eval.interval=50",
        "eval.episodes=2",
        "checkpoint.interval=0",
        "threads=1",
        "resume=auto",
        f"loss.alpha={alpha}",
        "critics=1,2,4",
        "seed=0,1",
        f"hydra.sweep.dir={path / 'sensitivity_critics'}",
        "hydra.sweep.subdir=${critics}/seed_${seed}",
    ]
    jobs = sweep_jobs(
        OverridesParser.create().parse_overrides(arguments[:-2])
    )  # a plain Hydra sweep: every value with every seed
    assert len(jobs) == 6
    cfg = compose_config(jobs[-1])
    assert (cfg.critics, cfg.seed, cfg.loss.alpha, cfg.collector.total_frames) == (4, 1, alpha, 100)
    assert study.main([str(path), "--sensitivity", "gamma=0.9"]) == 2  # not a setting of the study
    assert "give one of the study's settings" in capsys.readouterr().err

    # values chosen for it: the other choices of a categorical setting; a linear one's ends and
    # the midpoints to the best value
    assert study.main([str(path), "--sensitivity", "critics"]) == 0
    others = [c for c in (1, 2, 4, 8) if c != best.params["critics"]]
    assert f"critics={','.join(map(str, others))}" in capsys.readouterr().out.split()
    assert study.main([str(path), "--sensitivity-top", "1"]) == 0  # alpha explains the return
    (line,) = capsys.readouterr().out.splitlines()
    expected = sorted({0.05, float(f"{(0.05 + alpha) / 2:.3g}"), float(f"{(alpha + 1) / 2:.3g}"), 1.0})
    assert f"loss.alpha={','.join(map(str, expected))}" in line.split()

    # the runs those arguments make, by hand: each value's seeds; the best trial's own value comes
    # from the study, and a value whose seeds have not all finished is left out
    grid = path / "sensitivity_critics"
    for critics in (1, 2, 4, 8):
        for seed in (0, 1):
            run = grid / str(critics) / f"seed_{seed}"
            (run / ".hydra").mkdir(parents=True)
            _write_run_config(run, seed=seed, alpha=alpha, critics=critics)
            if critics == best.params["critics"] or (critics == 8 and seed == 1):
                continue  # the best's value is not rerun; critics=8 has a seed still running
            objective = 10.0 * critics + 4 * seed
            (run / "summary.json").write_text(json.dumps({"objective": objective, "interrupted": False}))
    (path / "sensitivity_arguments.txt").write_text("the sweeps' arguments\n")  # a file, not a sweep
    assert list(study.sensitivity_curves(stored, str(path))) == ["critics"]
    curve = study.sensitivity_curves(stored, str(path))["critics"]
    expected = [(c, 10.0 * c + 2, 10.0 * c, 10.0 * c + 4) for c in (1, 2, 4) if c != best.params["critics"]]
    if best.params["critics"] != 8:
        expected.append((best.params["critics"], 100 * alpha, 100 * alpha - 1, 100 * alpha + 1))
    assert [p[0] for p in curve] == [p[0] for p in sorted(expected)]
    assert [v for p in curve for v in p[1:]] == pytest.approx([v for p in sorted(expected) for v in p[1:]])
    report = {**study.study_report(stored, str(path)), "sensitivity": study.sensitivity_curves(stored, str(path))}
    fig = study.study_figure(report, str(tmp_path / "study.png"))
    pareto, importances, curve_axes = fig.axes
    (front,) = pareto.get_lines()[-1:]
    assert list(front.get_xdata()) == [p["gflops"] for p in report["pareto"]]
    assert curve_axes.get_xlabel() == "critics"
    saved = imread(tmp_path / "study.png")  # the figure drawn: 3 panels of 4.2 x 3.6 inches at 90 dpi
    assert saved.shape[:2] == (324, 1134) and saved.std() > 0


def test_sensitivity_values_around_a_log_scaled_best_reach_past_the_searched_range():
    from optuna.distributions import LogUniformDistribution

    # a learning rate best at its range's top: x 3 asks whether higher is better still
    assert study.sensitivity_values(LogUniformDistribution(3e-5, 3e-3), 0.00288) == [0.000288, 0.00096, 0.00864]
    # near the bottom: best / 10 would fall far below the range and is left out
    assert study.sensitivity_values(LogUniformDistribution(3e-5, 3e-3), 4e-5) == [1.33e-05, 0.00012]


def _rows(table: str) -> list[list[str]]:
    """A markdown table's body as stripped cells."""
    lines = [line for line in table.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]


def test_the_study_tables_give_the_best_trial_with_its_seeds_range_and_the_front(two_objective_sweep, capsys):
    path, stored = two_objective_sweep
    assert study.main([str(path), "--markdown"]) == 0
    best_part, rest = capsys.readouterr().out.split("The Pareto front, cheapest first:")
    front_part, importance_part = rest.split("What each setting")
    best = max(stored.trials, key=lambda t: t.values[0])
    alpha = 100 * best.params["loss.alpha"]
    rows = dict(_rows(best_part))
    assert rows["return (AUC)"] == f"{alpha:.0f} [{alpha - 1:.0f}, {alpha + 1:.0f}]"  # the mean, the seeds' range
    assert rows["critics"] == str(best.params["critics"]) and rows["GFLOPs per env step"] == f"{best.values[1]:g}"
    front = _rows(front_part)
    assert [int(r[0]) for r in front] == [p.number for p in sorted(stored.best_trials, key=lambda t: t.values[1])]
    assert _rows(importance_part)[0][0] == "loss.alpha"  # the setting the return depends on, first


@pytest.mark.parametrize(
    "seeds, message",
    [
        ("[]", "hydra.sweeper.seeds=[]: a trial needs one or more seeds, each an integer >= 0"),
        ("[0,-1]", "hydra.sweeper.seeds=[0, -1]: a trial needs one or more seeds, each an integer >= 0"),
        ("[0,0]", "hydra.sweeper.seeds=[0, 0]: a seed given twice would run twice in one directory"),
    ],
)
def test_a_study_without_seeds_or_with_one_twice_is_one_line_before_anything_starts(seeds, message):
    from cbdpi.command_line import check_command_line
    from cbdpi.errors import ConfigError
    from conftest import ROOT

    args = ["-m", "+search=cbdpi", "env=Pendulum-v1", f"hydra.sweeper.seeds={seeds}"]
    with pytest.raises(ConfigError) as err:
        check_command_line(args, str(ROOT / "conf"))
    assert str(err.value) == message
    check_command_line([*args[:-1], "hydra.sweeper.seeds=[0,1]"], str(ROOT / "conf"))  # distinct seeds pass


def test_the_transfer_table_sets_each_envs_best_value_and_rank_beside_how_far_apart_they_are():
    def report(name, rho, critics, greedy, ranks, gamma=0.95):
        return {
            "study": name,
            "best": {
                "overrides": [
                    f"loss.rho={rho}",
                    f"critics={critics}",
                    f"loss.greedy_q='{greedy}'",
                    f"loss.gamma={gamma}",
                ]
            },
            "importances": {"return": dict.fromkeys(ranks, 0.1)},
        }

    pendulum = report("cbdpi_Pendulum-v1", 40.0, 4, "min", ["critics", "loss.rho", "loss.greedy_q"])
    lander = report("cbdpi_LunarLanderContinuous-v3", 10.0, 4, "q_a", ["loss.greedy_q", "critics", "loss.rho"], 0.99)
    facts = {
        "cbdpi_Pendulum-v1": {"reward_spread": 10.0, "time_limit": 200},
        "cbdpi_LunarLanderContinuous-v3": {"reward_spread": 2.5, "time_limit": None},
    }
    table = study.transfer_table([pendulum, lander], facts)
    assert table.loc["critics"].tolist() == ["4 (#1)", "4 (#2)", "same"]
    assert table.loc["loss.rho"].tolist() == ["40 (#2)", "10 (#3)", "4 x"]
    assert table.loc["loss.greedy_q"].tolist() == ["min (#3)", "q_a (#1)", "differ"]
    assert table.loc["loss.gamma", "best values"] == "1.04 x"  # close, not the same
    # in the rule's units rho agrees where the raw values are 4 x apart: 4 reward spreads on both
    assert table.loc["loss.rho / reward spread"].tolist() == ["4 (#2)", "4 (#3)", "same"]
    # gamma's horizon per time limit, where the env has one: 1 / (1 - 0.95) = 20 steps of 200
    horizon = table.loc["horizon 1/(1-gamma) / time limit"]
    assert horizon["cbdpi_Pendulum-v1"] == "0.1" and horizon["best values"] == "one study"
    assert horizon["cbdpi_LunarLanderContinuous-v3"] == "–"  # no time limit: no horizon per limit
    assert "warm-up / median random episode" not in table.index  # no study searched it


def test_the_best_trial_on_fresh_seeds_is_reported_beside_the_seeds_it_was_picked_on(two_objective_sweep, capsys):
    path, stored = two_objective_sweep
    best = max(stored.trials, key=lambda t: t.values[0])
    alpha, critics = best.params["loss.alpha"], best.params["critics"]
    assert study.main([str(path), "--fresh-seeds", "3,4"]) == 0
    arguments = capsys.readouterr().out.split()
    assert arguments[-3:] == [
        "seed=3,4",
        f"hydra.sweep.dir={path / 'best_fresh_seeds'}",
        "hydra.sweep.subdir=seed_${seed}",
    ]
    assert f"loss.alpha={alpha}" in arguments and f"critics={critics}" in arguments
    assert study.main([str(path), "--fresh-seeds", "1,3"]) == 2  # seed 1 is one the study ran
    assert "fresh ones are others" in capsys.readouterr().err

    for seed, objective in ((3, 50.0), (4, 70.0), (5, None)):  # seed 5 still running
        run = path / "best_fresh_seeds" / f"seed_{seed}"
        (run / ".hydra").mkdir(parents=True)
        _write_run_config(run, seed=seed, alpha=alpha, critics=critics)
        if objective is not None:
            (run / "summary.json").write_text(json.dumps({"objective": objective, "interrupted": False}))
    other = path / "best_fresh_seeds" / "seed_6"  # a run of other settings: not the best trial's
    (other / ".hydra").mkdir(parents=True)
    _write_run_config(other, seed=6, alpha=alpha / 2, critics=critics)
    (other / "summary.json").write_text(json.dumps({"objective": 0.0, "interrupted": False}))
    assert study.fresh_seed_results(stored, str(path)) == {"3": 50.0, "4": 70.0}
    assert study.main([str(path), "--markdown"]) == 0
    assert "The best trial on 2 fresh seeds (3, 4: not the ones it was picked on): mean 60 [50, 70]." in (
        capsys.readouterr().out
    )


def test_one_command_writes_every_studys_tables_and_figure_and_the_transfer_table(two_objective_sweep, tmp_path):
    path, stored = two_objective_sweep
    pendulum, car = tmp_path / "export_pendulum", tmp_path / "export_car"
    assert study.main([str(path), "--export", str(pendulum)]) == 0
    saved = json.loads((pendulum / "study.json").read_text())
    car.mkdir()
    (car / "study.json").write_text(json.dumps({**saved, "study": "cbdpi_MountainCarContinuous-v0"}))
    doc = tmp_path / "docs" / "studies.md"
    doc.parent.mkdir()
    assert study.main([str(pendulum), "--document", str(doc), "--transfer", str(car)]) == 0
    # a sweep directory serves as well as an export: its report carries the search distributions too
    assert study.full_report(stored, str(path))["distributions"] == saved["distributions"]
    assert study.main([str(path), "--document", str(doc), "--transfer", str(car)]) == 0
    text = doc.read_text()
    assert text.count("\n## ") == 4  # two studies, the transfer table and the rule's decisions
    assert "## Pendulum-v1" in text and "## MountainCarContinuous-v0" in text and "## What transfers" in text
    decided = {row[0]: row[1:] for row in _rows(text.split("## What the rule takes from them")[1])}
    assert decided["`loss.alpha`"][0] == "constant"  # the same best trial twice: the envs agree
    assert (doc.parent / "study_Pendulum-v1.png").is_file() and (
        doc.parent / "study_MountainCarContinuous-v0.png"
    ).is_file()
    transfer = _rows(text.split("## What transfers")[1].split("## What the rule")[0])
    by_setting = {row[0]: row[1:] for row in transfer}
    assert by_setting["critics"][-1] == "same" and by_setting["loss.alpha"][-1] == "same"  # the same best trial twice
