"""cbdpi.plot on fabricated run directories with known curves, and the benchmark grid's commands."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from cbdpi import plot

STEPS = [1000, 2000, 3000, 4000, 5000]
OFFSETS = {"base": (-100.0, 0.0, 100.0), "ablation": (-200.0, 0.0, 300.0)}


def _make_run(run_dir: Path, algo, seed, overrides, returns, seconds, env="Pendulum-v1"):
    (run_dir / ".hydra").mkdir(parents=True)
    config = {"algo": algo, "seed": seed, "env": {"name": env}, "logger": {"exp_name": f"cbdpi_{env}"}}
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config))
    (run_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    summary = {
        "eval_returns": [[s, r] for s, r in zip(STEPS, returns)],
        "frames": STEPS[len(returns) - 1] if returns else 0,
        "seconds": seconds,
        "interrupted": False,
        "last_eval_return": returns[-1] if returns else None,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary))


@pytest.fixture
def runs_dir(tmp_path):
    """2 labels x 3 seeds, as a Hydra multirun lays them out: <out>/<env>/<cell>/<job>.

    base:     return_k(i) = -1000 + 200 i + (-100, 0, 100)_k  at step 1000 (i + 1), i = 0..4
    ablation: return_k(i) = -1200 + 200 i + (-200, 0, 300)_k, seed 2 stopped after 4000 steps
    """
    out = tmp_path / "runs"
    for seed, off in enumerate(OFFSETS["base"]):
        overrides = ["env=Pendulum-v1", "algo=cbdpi", f"seed={seed}", "compile=false", "threads=1"]
        overrides += ["logger.backend=none", "collector.total_frames=5000", "hydra.launcher.n_jobs=3"]
        returns = [-1000 + 200 * i + off for i in range(5)]
        _make_run(out / "Pendulum-v1" / "cbdpi" / str(seed), "cbdpi", seed, overrides, returns, 100 + 10 * seed)
    for seed, off in enumerate(OFFSETS["ablation"]):
        overrides = ["env=Pendulum-v1", "algo=cbdpi", f"seed={seed}", "network.dueling=false"]
        returns = [-1200 + 200 * i + off for i in range(4 if seed == 2 else 5)]
        _make_run(out / "Pendulum-v1" / "ablation" / str(seed), "cbdpi", seed, overrides, returns, 200)
    return out


def test_load_runs_labels_and_skips_runs_without_returns(runs_dir, capsys):
    empty = runs_dir / "Pendulum-v1" / "crashed" / "0"
    _make_run(empty, "sac", 0, ["algo=sac"], [], 1.0)  # eval_returns: []
    runs = plot.load_runs([runs_dir])
    assert len(runs) == 6
    assert {run.label for run in runs} == {"cbdpi", "cbdpi network.dueling=false"}
    assert "crashed/0: no evaluation returns, skipped" in capsys.readouterr().err
    assert plot.run_label("sac", ["seed=3", "hydra/launcher=joblib", "+logger.backend=csv"]) == "sac"


def test_table_numbers_match_hand_computed_ones(runs_dir, tmp_path):
    runs = plot.load_runs([runs_dir])
    table_path = tmp_path / "docs" / "results.md"
    table = plot.write_table(runs, table_path, steps=[3000, 5000], thresholds={"Pendulum-v1": -400})
    assert table_path.read_text() == table
    rows = {row.label: row for row in plot.summarize(runs, [3000, 5000], {"Pendulum-v1": -400})}
    base, ablation = rows["cbdpi"], rows["cbdpi network.dueling=false"]

    # base at 3000 (i = 2): -600 + (-100, 0, 100) -> mean -600, std sqrt(2/3) * 100
    assert base.seeds == 3
    assert base.at_steps[3000] == pytest.approx((-600.0, (2 / 3) ** 0.5 * 100, 3))
    # first step >= -400: seed 0 at 5000 (-300), seeds 1, 2 at 4000 (-400, -300)
    assert sorted(base.reached) == [4000, 4000, 5000] and base.median_steps == 4000
    assert base.seconds == pytest.approx(110)
    # ablation at 3000: (-1000, -800, -500); at 5000 only seeds 0, 1: (-600, -400)
    assert ablation.at_steps[3000][0] == pytest.approx(-2300 / 3)
    assert ablation.at_steps[5000] == pytest.approx((-500.0, 100.0, 2))
    # seed 0 never reaches -400 (max -600); seed 1 at 5000, seed 2 at 4000 (-300)
    assert sorted(ablation.reached) == [4000, 5000] and ablation.median_steps == 4500

    assert "| label | seeds | eval @ 3000 | eval @ 5000 | steps to ≥ -400 | wall time (s) |" in table
    assert "| cbdpi | 3 | -600.0 ± 81.6 | -200.0 ± 81.6 | 4000 (4000, 4000, 5000; 3/3) | 110 |" in table
    assert (
        "| cbdpi network.dueling=false | 3 | -766.7 ± 205.5 | -500.0 ± 100.0 (2/3) | 4500 (4000, 5000; 2/3) | 200 |"
        in table
    )


def test_default_steps_are_common_steps_of_the_shortest_run(runs_dir):
    runs = plot.load_runs([runs_dir])
    # shortest run: 4000 steps -> 25/50/75/100 % = 1000, 2000, 3000, 4000
    assert plot.default_steps(runs) == [1000, 2000, 3000, 4000]
    table = plot.write_table(runs)
    assert "| cbdpi | 3 | -1000.0 ± 81.6 | -800.0 ± 81.6 | -600.0 ± 81.6 | -400.0 ± 81.6 | 110 |" in table


def test_curves_mean_and_std_over_seeds(runs_dir):
    groups = plot.group_runs(plot.load_runs([runs_dir]))
    steps, mean, std = plot.mean_curve(groups["Pendulum-v1", "cbdpi network.dueling=false"])
    assert steps.tolist() == [1000, 2000, 3000, 4000]  # the range every seed covers
    assert mean.tolist() == pytest.approx([-1200 + 200 * i + 100 / 3 for i in range(4)])
    assert std[0] == pytest.approx(205.48, abs=0.01)
    # the dashed continuation: from the common end (all three seeds) to 5000 (seeds 0 and 1)
    steps, mean, std = plot.mean_curve(groups["Pendulum-v1", "cbdpi network.dueling=false"], beyond=True)
    assert steps.tolist() == [4000, 5000] and mean.tolist() == pytest.approx([-600 + 100 / 3, -500])
    assert std[1] == pytest.approx(100)
    assert plot.mean_curve(groups["Pendulum-v1", "cbdpi"], beyond=True) is None  # all seeds end together


def test_cli_writes_png_and_table(runs_dir, tmp_path, capsys):
    png, md = tmp_path / "out" / "curves.png", tmp_path / "out" / "results.md"
    args = [str(runs_dir), "--out", str(png), "--table", str(md), "--threshold", "Pendulum-v1=-400,Other-v0=1"]
    assert plot.main([*args, "--steps", "3000,5000"]) == 0
    assert png.stat().st_size > 1000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "4500 (4000, 5000; 2/3)" in md.read_text() and "per seed" not in md.read_text()
    assert plot.main([*args, "--steps", "3000,5000", "--per-seed"]) == 0
    # ablation seed 2 (offset 300, 4000 steps): -1200 + 300 + 400 = -500 at 3000, none at 5000
    assert "## Pendulum-v1, per seed" in md.read_text()
    # ... and its evaluations -900, -700, -500, -300 first reach -400 at 4000
    assert "| cbdpi network.dueling=false | 2 | 4000 | -500 / – | – | 4000 | 200 |" in md.read_text()
    assert "cbdpi.plot: 6 runs" in capsys.readouterr().out


def test_no_run_found_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert plot.main([str(tmp_path / "empty"), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"cbdpi.plot: error: no run directory with evaluation returns found under {tmp_path / 'empty'}"
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(plot.NoRunsError):
        plot.load_runs([tmp_path / "empty"])


def test_train_threshold_and_per_env_steps(runs_dir, tmp_path):
    # two MountainCar runs: seed 0's training episodes reach the goal (return > 0) at 3000, seed 1 never
    episodes = {0: [(999, -30.0), (1998, -25.0), (3000, 92.5), (3999, 95.0)], 1: [(999, -30.0), (1998, -1.0)]}
    for seed, rows in episodes.items():
        run_dir = runs_dir / "MountainCarContinuous-v0" / "sac" / str(seed)
        _make_run(run_dir, "sac", seed, ["algo=sac"], [0.0] * 4, 50, env="MountainCarContinuous-v0")
        csv_path = run_dir / "cbdpi_MountainCarContinuous-v0" / "scalars" / "train" / "episode_return.csv"
        csv_path.parent.mkdir(parents=True)
        csv_path.write_text("".join(f"{step},{value}\n" for step, value in rows))
    md = tmp_path / "results.md"
    args = [str(runs_dir), "--out", str(tmp_path / "c.png"), "--table", str(md)]
    args += ["--steps", "3000,5000", "--steps", "MountainCarContinuous-v0=2000,4000"]
    assert plot.main([*args, "--train-threshold", "MountainCarContinuous-v0=0"]) == 0
    sections = {part.split("\n", 1)[0]: part for part in md.read_text().split("## ")[1:]}
    mountaincar, pendulum = sections["MountainCarContinuous-v0"], sections["Pendulum-v1"]
    assert "| label | seeds | eval @ 2000 | eval @ 4000 | first training episode ≥ 0 | wall time (s) |" in mountaincar
    assert "| sac | 2 | 0.0 ± 0.0 | 0.0 ± 0.0 | 3000 (1/2) | 50 |" in mountaincar
    assert "eval @ 3000 | eval @ 5000 | wall time (s) |" in pendulum  # no train threshold for this env
    assert "first training episode" not in pendulum
    with pytest.raises(SystemExit):
        plot.main([*args, "--train-threshold", "MountainCarContinuous-v0"])  # no =NUMBER


def _write_train_episodes(run_dir: Path, env: str, rows):
    csv_path = run_dir / f"cbdpi_{env}" / "scalars" / "train" / "episode_return.csv"
    csv_path.parent.mkdir(parents=True)
    csv_path.write_text("".join(f"{step},{value}\n" for step, value in rows))


def test_smoothed_training_return_and_its_crossings_hand_computed(tmp_path):
    # window 2: seed 0's episodes -120, -110, -80, 20, 60 end at 100, 300, 600, 900, 1000, so its
    # means are -115 @300, -95 @600, -30 @900, 40 @1000; seed 1's -130, -130, -90, -50 give
    # -130 @400, -110 @500, -70 @800
    env = "BipedalWalker-v3"
    episodes = {
        0: [(100, -120.0), (300, -110.0), (600, -80.0), (900, 20.0), (1000, 60.0)],
        1: [(200, -130.0), (400, -130.0), (500, -90.0), (800, -50.0)],
    }
    for seed, rows in episodes.items():
        run_dir = tmp_path / env / "cbdpi" / str(seed)
        _make_run(run_dir, "cbdpi", seed, ["algo=cbdpi"], [-100.0, -90.0], 10, env=env)
        _write_train_episodes(run_dir, env, rows)
    runs = plot.load_runs([tmp_path])
    seed0 = next(r for r in runs if r.seed == 0)
    steps, values = seed0.smoothed_train(window=2)
    assert steps.tolist() == [300, 600, 900, 1000] and values.tolist() == [-115, -95, -30, 40]
    assert seed0.first_smoothed_train_step(-100, window=2) == 600
    assert seed0.first_smoothed_train_step(0, window=2) == 1000
    assert seed0.smoothed_train_at(250, window=2) is None  # no full window yet
    assert seed0.smoothed_train_at(2000, window=2) == 40 and seed0.smoothed_train_at(2001, window=2) is None
    in_flight = tmp_path / env / "cbdpi" / "2"  # no summary.json yet: reached its last logged step
    _make_run(in_flight, "cbdpi", 2, ["algo=cbdpi"], [-100.0], 10, env=env)
    # what a run stopped by a signal leaves; resumed, it logs on past it: the CSV logs are newer
    (in_flight / "summary.json").write_text(json.dumps({"interrupted": True, "frames": 100, "eval_returns": []}))
    (in_flight / "cbdpi_BipedalWalker-v3" / "scalars" / "eval").mkdir(parents=True)
    (in_flight / "cbdpi_BipedalWalker-v3" / "scalars" / "eval" / "return.csv").write_text("500,-100.0\n")
    _write_train_episodes(in_flight, env, [(300, -90.0), (700, -70.0)])
    [running] = [r for r in plot.load_runs([in_flight]) if r.seed == 2]
    assert running.frames == 700 and running.smoothed_train_at(700, window=2) == -80
    assert running.smoothed_train_at(701, window=2) is None  # not held past where the run is
    shutil.rmtree(in_flight)
    # a seed without a full window yet (seed 2, one episode): no step has every seed, so the
    # label's whole training curve is the dashed one, over the seeds there are
    young = tmp_path / env / "cbdpi" / "2"
    _make_run(young, "cbdpi", 2, ["algo=cbdpi"], [-100.0], 10, env=env)
    _write_train_episodes(young, env, [(150, -140.0)])
    with_young = [*runs, plot.load_run(young)]
    assert plot.mean_train_curve(with_young, window=2) is None
    steps, mean, _ = plot.mean_train_curve(with_young, window=2, beyond=True)
    # seed 0's windows: -115 @300, -95 @600, -30 @900, 40 @1000; seed 1's: -130 @400, -110 @500, -70 @800
    assert steps.tolist() == [300, 400, 500, 600, 800, 900, 1000]
    assert mean.tolist() == [-115, -122.5, -112.5, -102.5, -82.5, -30, 40]
    assert plot.plot_curves(with_young, tmp_path / "young.png", train_window=2).stat().st_size > 0
    shutil.rmtree(young)
    [row] = plot.summarize(runs, steps=[600, 900], train_crossings={env: [-100.0, 0.0]}, train_window=2)
    # train @ 600: seed 0 -95, seed 1 -110 (its window ending at 500) -> mean -102.5, std 7.5
    assert row.train_at_steps[600] == pytest.approx((-102.5, 7.5, 2))
    assert row.train_at_steps[900] == pytest.approx((-50.0, 20.0, 2))  # -30 and -70
    assert row.crossings == {-100.0: (600, 800), 0.0: (1000,)}
    table = plot.format_table([row], train_window=2)
    assert "| train @ 600 | train @ 900 | train ≥ -100 | train ≥ 0 |" in table
    assert "| -102.5 ± 7.5 | -50.0 ± 20.0 | 700 (600, 800; 2/2) | 1000 (1/2) |" in table
    png = tmp_path / "curves.png"
    assert plot.main([str(tmp_path), "--out", str(png), "--train-window", "2", "--train-crossing", f"{env}=-100"]) == 0
    assert png.stat().st_size > 0
    with pytest.raises(SystemExit):
        plot.main([str(tmp_path), "--out", str(png), "--train-window", "0"])


def test_share_of_episodes_the_env_ended_logged_or_derived_from_episode_lengths(tmp_path):
    env = "BipedalWalker-v3"
    one_by_one = {"num_envs": 1, "max_episode_steps": 100}
    # seed 0 did not log it: episodes end at 100, 200, 230, 260 -> lengths 100, 100, 30, 30 ->
    # ended by the env (shorter than the 100-step limit): no, no, yes, yes
    derived = tmp_path / env / "cbdpi" / "0"
    _make_run(derived, "cbdpi", 0, ["algo=cbdpi"], [-100.0, -90.0], 10, env=env)
    config = yaml.safe_load((derived / "config.yaml").read_text())
    config["env"].update(one_by_one)
    config["collector"] = {"frames_per_batch": 1, "num_collectors": 1}
    (derived / "config.yaml").write_text(yaml.safe_dump(config))
    _write_train_episodes(derived, env, [(100, -50.0), (200, -40.0), (230, -120.0), (260, -110.0)])
    # seed 1 logged it (train.py's train/episode_terminated), which wins over any derivation
    logged = tmp_path / env / "cbdpi" / "1"
    _make_run(logged, "cbdpi", 1, ["algo=cbdpi"], [-100.0, -90.0], 10, env=env)
    _write_train_episodes(logged, env, [(100, -50.0), (130, -120.0)])
    (logged / f"cbdpi_{env}" / "scalars" / "train" / "episode_terminated.csv").write_text("100,0.0\n130,1.0\n")
    runs = {run.seed: run for run in plot.load_runs([tmp_path])}
    assert [ended for _, ended in runs[0].train_terminated] == [0.0, 0.0, 1.0, 1.0]
    assert runs[1].train_terminated == ((100.0, 0.0), (130.0, 1.0))
    assert runs[0].terminated_share_at(230, window=2) == 0.5 and runs[0].terminated_share_at(260, window=2) == 1.0
    steps, mean, std = plot.mean_terminated_curve([runs[0]], window=2)  # the figure's third panel
    assert steps.tolist() == [200, 230, 260] and mean.tolist() == [0.0, 0.5, 1.0] and std.tolist() == [0, 0, 0]
    [row] = plot.summarize(list(runs.values()), steps=[200, 260], train_crossings={env: [-100.0]}, train_window=2)
    assert row.terminated_at_steps[200] == pytest.approx((0.25, 0.25, 2))  # seed 0: 0, seed 1: 0.5
    assert row.terminated_at_steps[260] == pytest.approx((0.75, 0.25, 2))  # 1 and 0.5
    table = plot.format_table([row], train_window=2)
    assert "| ended early @ 200 | ended early @ 260 |" in table and "| 25% ± 25 | 75% ± 25 |" in table
    assert "'Ended early': the share" in table
    # per seed (window 2): seed 0's last window (-120, -110) ends at 260, its first (-50, -40) at 200
    # is past -100; the env ended 2 of its 4 episodes, both after 200; seed 1: 1 of 2, none after 200
    seeds = plot.format_seed_table(list(runs.values()), [200, 2000], {env: [-100.0]}, train_window=2)
    assert "| label | seed | frames | eval @ 200 / 2000 | training return (last 2 episodes, at step) |" in seeds
    assert "| train ≥ -100 | training episodes ended early: all / after 200 | wall time (s) |" in seeds
    assert "| cbdpi | 0 | 2000 | – / -90 | -115.0 (260) | 200 | 2 of 4 / 2 of 2 | 10 |" in seeds
    assert "| cbdpi | 1 | 2000 | – / -90 | -85.0 (130) | 130 | 1 of 2 / 0 of 0 | 10 |" in seeds
    # an env whose episodes all ran to the time limit (Pendulum never terminates): no column
    pendulum = tmp_path / "Pendulum-v1" / "cbdpi" / "0"
    _make_run(pendulum, "cbdpi", 0, ["algo=cbdpi"], [-100.0, -90.0], 10)
    (pendulum / "config.yaml").write_text(yaml.safe_dump({**config, "env": {"name": "Pendulum-v1", **one_by_one}}))
    _write_train_episodes(pendulum, "Pendulum-v1", [(100, -50.0), (200, -40.0)])
    [row] = plot.summarize([plot.load_run(pendulum)], steps=[200], train_crossings={"Pendulum-v1": [-100.0]})
    assert row.train_at_steps is not None and row.terminated_at_steps is None
    assert "nded early" not in plot.format_table([row])
    assert "nded early" not in plot.format_seed_table([plot.load_run(pendulum)], [200])
    # several envs per collector: episode lengths cannot be read off the end steps, so no column
    config["env"]["num_envs"] = 4
    (derived / "config.yaml").write_text(yaml.safe_dump(config))
    assert plot.load_run(derived).train_terminated == ()
    seeds = plot.format_seed_table([plot.load_run(derived), runs[1]], [200, 2000], train_window=2)
    assert "| cbdpi | 0 | 2000 | – / -90 | -115.0 (260) | – | 10 |" in seeds  # unknown, not "0 of 0"
    # a registered Gymnasium env without its own limit in the config: the registry's (1600 steps)
    cfg = OmegaConf.create({"env": {"name": env, "constructor": "torchrl.envs.GymEnv", "max_episode_steps": None}})
    assert plot._time_limit(cfg) == 1600
    cfg.env.max_episode_steps = 500
    assert plot._time_limit(cfg) == 500


def test_ended_early_panel_for_each_env_whose_episodes_ended_early(tmp_path):
    def run(env, label, seed, terminated):
        return plot.Run(
            tmp_path / env / label / str(seed),
            env,
            label,
            seed,
            np.array([10.0, 20.0]),
            np.array([-100.0, -90.0]),
            None,
            ((10.0, -50.0), (20.0, -40.0)),
            20.0,
            terminated,
        )

    fell = ((10.0, 1.0), (20.0, 0.0))
    runs = [
        run("BipedalWalker-v3", "cbdpi", 0, fell),
        run("BipedalWalker-v3", "sac", 0, ()),  # not known how its episodes ended: no curve, still a panel
        run("Pendulum-v1", "cbdpi", 0, ((10.0, 0.0), (20.0, 0.0))),  # all ran to the time limit
    ]
    assert plot.figure_panels(runs) == {
        "BipedalWalker-v3": ["eval", "train", "ended early"],
        "Pendulum-v1": ["eval", "train"],
    }
    assert plot.mean_terminated_curve([runs[1]], window=1) is None
    assert plot.plot_curves(runs, tmp_path / "two_envs.png", train_window=1).stat().st_size > 1000
    no_train = [plot.Run(r.path, r.env, r.label, r.seed, r.steps, r.returns, None) for r in runs]
    assert plot.figure_panels(no_train) == {"BipedalWalker-v3": ["eval"], "Pendulum-v1": ["eval"]}


def test_the_figure_shows_each_label_mean_curve_with_its_seed_count(runs_dir):
    fig = plot.curves_figure(plot.load_runs([runs_dir]), thresholds={"Pendulum-v1": -400})
    eval_ax = fig.axes[0]
    assert eval_ax.get_title() == "Pendulum-v1" and eval_ax.get_ylabel() == "deterministic eval return"
    assert eval_ax.get_xlabel() == "env steps"
    lines = {line.get_label(): line for line in eval_ax.get_lines() if not line.get_label().startswith("_")}
    base = lines["cbdpi (n=3)"]  # the mean over seeds: the offsets -100, 0, 100 cancel
    assert base.get_xdata().tolist() == STEPS
    assert base.get_ydata().tolist() == pytest.approx([-1000 + 200 * i for i in range(5)])
    ablation = lines["cbdpi network.dueling=false (n=3; dashed: fewer seeds)"]
    assert ablation.get_xdata().tolist() == STEPS[:4]  # the range all three seeds cover, solid
    # dashed: the ablation's continuation from 4000 on (seeds 0 and 1), then the threshold
    dashed = [line.get_ydata()[0] for line in eval_ax.get_lines() if line.get_linestyle() == "--"]
    assert dashed == pytest.approx([-600 + 100 / 3, -400])
