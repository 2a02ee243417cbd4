"""cbdpi.analysis: rliable's statistics on hand-checkable scores, and the tables and figure data
made from run directories."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from cbdpi import analysis
from cbdpi.run_logs import load_runs


def test_iqm_trims_a_quarter_from_each_end_and_its_interval_holds_it():
    scores = np.array([[0.0], [1.0], [2.0], [3.0], [100.0]])  # 5 runs: trims one from each end
    iqm, low, high = analysis.iqm_interval(scores, reps=500)
    assert iqm == pytest.approx(2.0)
    assert 0.0 <= low <= iqm <= high <= 100.0
    three = np.array([[1.0], [2.0], [6.0]])  # 3 runs: int(0.75) = 0 trimmed, the mean
    assert analysis.iqm_interval(three, reps=200)[0] == pytest.approx(3.0)


def test_probability_of_improvement_on_separated_and_equal_scores():
    high, low = np.array([[10.0], [11.0], [12.0]]), np.array([[0.0], [1.0], [2.0]])
    assert analysis.probability_of_improvement(high, low, reps=200) == (1.0, 1.0, 1.0)
    p, lo, hi = analysis.probability_of_improvement(low, low, reps=200)
    assert p == pytest.approx(0.5) and lo <= 0.5 <= hi


def _run(path: Path, algo: str, seed: int, returns, episodes=(), env="BipedalWalker-v3", code=None):
    (path / ".hydra").mkdir(parents=True)
    config = {"algo": algo, "seed": seed, "env": {"name": env}, "schedule": {"critic_gradient_steps": 10}}
    (path / "config.yaml").write_text(yaml.safe_dump(config))
    (path / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"algo={algo}", f"seed={seed}"]))
    steps = [25_000 * (i + 1) for i in range(len(returns))]
    summary = {"eval_returns": [[s, r] for s, r in zip(steps, returns)], "frames": steps[-1], "seconds": 3600.0}
    summary |= {"updates": steps[-1], "interrupted": False, "code_version": code}
    (path / "summary.json").write_text(json.dumps(summary))
    if episodes:
        scalars = path / f"{algo}_{env}" / "scalars" / "train"
        scalars.mkdir(parents=True)
        (scalars / "episode_return.csv").write_text("".join(f"{s},{r}\n" for s, r, _ in episodes))
        (scalars / "episode_terminated.csv").write_text("".join(f"{s},{f}\n" for s, _, f in episodes))


def test_tables_give_iqm_cells_published_anchors_wall_time_and_improvement(tmp_path):
    for seed, offset in enumerate((0.0, 10.0, 20.0)):
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [100 + offset, 200 + offset], code="2bbee35" + "0" * 33)
        _run(tmp_path / "cbdpi" / str(seed), "cbdpi", seed, [-100 + offset, -50 + offset])
    runs = load_runs([tmp_path])
    text = analysis.format_tables(runs, {None: [25_000, 50_000]}, ["cbdpi"], {"cbdpi": "a8dd596"})
    rows = {line.split(" (`")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # 3 seeds: the IQM is their mean; 1 h for 50k steps is 2 h per 100k; one gradient step per env step
    assert rows["tqc"].startswith("| tqc (`2bbee35`) | 3 | 110 [")
    assert "| 210 [" in rows["tqc"] and rows["tqc"].endswith("| 2.0 | 1.00 |")
    assert rows["cbdpi"].startswith("| cbdpi (`a8dd596`) | 3 | -90 [")  # the commit given for runs that lack it
    assert rows["cbdpi"].endswith("| 2.0 | 10.00 |")  # an update of Algorithm 1: 10 steps of each critic
    assert "| tqc (zoo agent): published, not measured here | 1 | – | 240 | – | – |" in text
    assert "| tqc | 0.00 [0.00, 0.00] (3) | 0.00 [0.00, 0.00] (3) |" in text  # every cbdpi run below every tqc run
    both = analysis.format_tables(runs, {None: [25_000, 50_000]}, ["cbdpi", "tqc", "sac"])  # no sac here: no table
    assert "P(cbdpi > label)" in both and "P(tqc > label)" in both and "P(sac > label)" not in both
    assert "| cbdpi | 1.00 [1.00, 1.00] (3) | 1.00 [1.00, 1.00] (3) |" in both
    assert "| tqc | -200 [-200, -200] (3) | -250 [-250, -250] (3) |" in text  # cbdpi - tqc, seed by seed
    one_seed = [run for run in runs if run.label == "tqc" or run.seed == 0]  # 1 seed of cbdpi: nothing to compare
    assert "P(cbdpi > label): not given, no step has 2 seeds of cbdpi" in analysis.format_tables(
        one_seed, {None: [25_000]}, ["cbdpi"]
    )


def test_improvement_compares_the_seeds_both_labels_have(tmp_path):
    # cbdpi's seeds 1-3 score 100 below tqc's on the same seeds (the same evaluation start
    # states); tqc's seed 0 alone scores -1000. On common seeds every cbdpi run is below every tqc
    # run (P = 0); over every run 3 of the 12 pairs would be above (P = 0.25).
    for seed, score in zip((1, 2, 3), (-10.0, -100.0, -50.0)):  # not in the order of the seeds
        _run(tmp_path / "cbdpi" / str(seed), "cbdpi", seed, [score])
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [score + 100.0])
    _run(tmp_path / "tqc" / "0", "tqc", 0, [-1000.0])
    runs = load_runs([tmp_path])
    cbdpi = [run for run in runs if run.label == "cbdpi"]
    tqc = [run for run in runs if run.label == "tqc"]
    x, y = analysis.paired_scores(list(reversed(cbdpi)), tqc, 25_000)  # rows by seed, whatever the order
    assert x.ravel().tolist() == [-10.0, -100.0, -50.0] and y.ravel().tolist() == [90.0, 0.0, 50.0]
    assert analysis.probability_of_improvement(x, y, reps=100)[0] == 0.0
    assert analysis.probability_of_improvement(
        analysis.scores_at(cbdpi, 25_000), analysis.scores_at(tqc, 25_000), reps=100
    )[0] == pytest.approx(0.25)
    text = analysis.format_tables(runs, {None: [25_000]}, ["cbdpi"])
    assert "| tqc | 0.00 [0.00, 0.00] (3) |" in text
    assert "| tqc | -100 [-100, -100] (3) |" in text  # seed by seed: 100 below on each
    # 2 common seeds: the mean difference without an interval
    two = analysis.format_tables([r for r in runs if r.seed != 3], {None: [25_000]}, ["cbdpi"])
    assert "| tqc | -100 (2) |" in two
    # a seed given twice, or a run without a seed: no pairing, P over every run, marked so
    assert analysis.paired_scores(cbdpi, [*tqc, dataclasses.replace(tqc[0])], 25_000) is None
    for run in cbdpi:
        run.seed = None
    assert analysis.paired_scores(cbdpi, tqc, 25_000) is None
    text = analysis.format_tables(cbdpi + tqc, {None: [25_000]}, ["cbdpi"])
    row = next(line for line in text.splitlines() if line.startswith("| tqc | 0.25 ["))
    assert row.endswith("] (3 vs 4 runs, unpaired) |")
    assert "| tqc | – |" in text  # no seed-by-seed difference


def test_paired_difference_is_the_mean_over_seeds():
    x, y = np.array([[0.0], [10.0], [-30.0]]), np.array([[0.0], [0.0], [0.0]])
    d, low, high = analysis.paired_difference(x, y, reps=500)
    assert d == pytest.approx(-20.0 / 3) and -30.0 <= low < d < high <= 10.0


def test_training_and_per_seed_tables_hand_computed(tmp_path):
    # seed s: episodes -120, -110, -80, 20 (+10 s) ending at 100, 300, 600, 900, the first two in
    # a fall; window 2: -115, -95, -30 (+10 s) at 300, 600, 900
    for seed in range(3):
        episodes = [(100, -120.0 + 10 * seed, 1.0), (300, -110.0 + 10 * seed, 1.0)]
        episodes += [(600, -80.0 + 10 * seed, 0.0), (900, 20.0 + 10 * seed, 0.0)]
        _run(
            tmp_path / "tqc" / str(seed), "tqc", seed, [100.0 + 10 * seed, 200.0 + 10 * seed], episodes, code="2bbee35"
        )
    runs = load_runs([tmp_path])
    env = "BipedalWalker-v3"
    text = analysis.format_tables(runs, {None: [300, 600]}, (), None, {env: [-100.0, 0.0]}, {env: 150.0}, window=2)
    header = "| label | train @ 0.3k | train @ 0.6k | train ≥ -100 | train ≥ 0 | eval ≥ 150 | falls after 0.3k |"
    assert header in text
    # 3 seeds: the IQM is the mean (-115, -105, -95 and -95, -85, -75); seed 2 crosses -100 at 300,
    # seeds 0 and 1 at 600; none reaches 0; every seed evaluates >= 150 first at 50k (200, 210, 220)
    row = next(line for line in text.splitlines() if line.startswith("| tqc | -105 ["))
    assert "| -85 [" in row
    assert row.endswith("| 600 (300, 600, 600; 3/3) | – (0/3) | 50000 (50000, 50000, 50000; 3/3) | 0 of 6 |")
    # per seed: 1 h for 50k steps, 2 of 4 episodes fell; the last window (-80, 20) ended at 900
    assert "| tqc | 0 | 2bbee35 | 50000 | – / – | -30 (900) | 600 | – | 2 of 4 | 1.00 |" in text
    assert "| tqc | 2 | 2bbee35 | 50000 | – / – | -10 (900) | 300 | – | 2 of 4 | 1.00 |" in text
    # an env none of whose episodes ended early (Pendulum's never do): no falls columns
    _run(tmp_path / "pendulum" / "0", "tqc", 0, [-150.0], [(200, -1200.0, 0.0), (400, -900.0, 0.0)], "Pendulum-v1")
    text = analysis.format_tables(load_runs([tmp_path]), {None: [400]}, window=1)
    pendulum = next(section for section in text.split("## ") if section.startswith("Pendulum-v1"))
    assert "| label | train @ 0.4k | eval ≥ -200 |" in pendulum and "falls" not in pendulum


def test_episode_table_numbers_episodes_and_marks_falls(tmp_path):
    episodes = [(100, -120.0, 1.0), (1700, -30.0, 0.0), (1800, -110.0, 1.0)]
    _run(tmp_path / "sac" / "0", "sac", 0, [1.0], episodes)
    table = analysis.episode_table(load_runs([tmp_path]))
    assert list(table.episode) == [1, 2, 3] and list(table.step) == [100, 1700, 1800]
    assert list(table.fell) == [1.0, 0.0, 1.0] and table.fell.cumsum().iloc[-1] == 2


def test_the_command_writes_the_table_and_a_figure_per_env(tmp_path, capsys):
    for seed in range(2):
        _run(tmp_path / "runs" / "td3" / str(seed), "td3", seed, [0.0, 10.0 * seed])
    out = tmp_path / "out" / "peers"
    assert analysis.main([str(tmp_path / "runs"), "--out", str(out), "--steps", "50000"]) == 0
    assert "| td3 (`" in Path(f"{out}.md").read_text()
    assert (
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--steps", "50000", "--name", "td3=TD3 (zoo)"]) == 0
    )
    assert "| TD3 (zoo) (`" in Path(f"{out}.md").read_text() and "| td3 (`" not in Path(f"{out}.md").read_text()
    with pytest.raises(SystemExit):  # a name for a label the runs do not have
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "td3 critics=2=short"])
    capsys.readouterr()
    with pytest.raises(SystemExit):  # a reference no run has, after the renaming
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "td3=TD3", "--reference", "td3"])
    assert "--reference: no label 'td3' among the runs" in capsys.readouterr().err
    assert Path(f"{out}_BipedalWalker-v3.png").stat().st_size > 0
    assert analysis.main([str(tmp_path / "empty"), "--out", str(out)]) == 2


def test_a_name_after_an_env_renames_the_label_in_that_env_only(tmp_path, capsys):
    for env in ("BipedalWalker-v3", "Pendulum-v1"):
        _run(tmp_path / "runs" / env / "td3" / "0", "td3", 0, [0.0, 10.0], env=env)
    out = tmp_path / "out" / "peers"
    assert analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "Pendulum-v1:td3=TD3 (zoo)"]) == 0
    bipedal, pendulum = Path(f"{out}.md").read_text().split("## Pendulum-v1")
    assert "| td3 (`" in bipedal and "TD3 (zoo)" not in bipedal
    assert "| TD3 (zoo) (`" in pendulum and "| td3 (`" not in pendulum
    # an env-scoped name wins over one for every env
    argv = [str(tmp_path / "runs"), "--out", str(out), "--name", "td3=TD3", "--name", "Pendulum-v1:td3=TD3 (zoo)"]
    assert analysis.main(argv) == 0
    bipedal, pendulum = Path(f"{out}.md").read_text().split("## Pendulum-v1")
    assert "| TD3 (`" in bipedal and "| TD3 (zoo) (`" in pendulum
    with pytest.raises(SystemExit):  # the label is not in that env
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "Pendulum-v1:tqc=TQC"])
    assert "--name: no label 'Pendulum-v1:tqc'" in capsys.readouterr().err


def test_the_figure_plots_the_iqm_the_episodes_and_the_cumulated_falls(tmp_path):
    episodes = [(100, -120.0, 1.0), (1700, -30.0, 0.0), (1800, -110.0, 1.0)]
    for seed in range(3):
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [10.0 * seed, 100.0 + 10.0 * seed], episodes)
    runs = load_runs([tmp_path])
    labels = analysis.group(runs)["BipedalWalker-v3"]
    fig = analysis.env_figure("BipedalWalker-v3", labels, analysis.episode_table(runs), reps=50)
    iqm_ax, per_episode_ax, _, falls_ax = fig.axes
    assert iqm_ax.get_title() == "BipedalWalker-v3: evaluation return, IQM and 95% CI"
    (iqm,) = [line for line in iqm_ax.get_lines() if line.get_label() == "tqc (3)"]
    # 3 seeds: nothing trimmed, the IQM is the mean of 0, 10, 20 and of 100, 110, 120
    assert iqm.get_xdata().tolist() == [25_000, 50_000] and iqm.get_ydata().tolist() == pytest.approx([10.0, 110.0])
    assert per_episode_ax.get_xlabel() == "training episode" and len(per_episode_ax.get_lines()) == 3  # a line per seed
    assert falls_ax.get_lines()[0].get_ydata().tolist() == [1.0, 1.0, 2.0]  # falls at episodes 1 and 3
    # an env whose episodes never end early (Pendulum's): no falls panel
    _run(tmp_path / "pendulum" / "0", "tqc", 0, [-150.0], [(200, -1200.0, 0.0), (400, -900.0, 0.0)], "Pendulum-v1")
    runs = load_runs([tmp_path])
    pendulum = analysis.env_figure("Pendulum-v1", analysis.group(runs)["Pendulum-v1"], analysis.episode_table(runs), 50)
    assert [ax.get_title() for ax in pendulum.axes][1:] == [
        "training return per episode (mean of 10)",
        "the same, against env steps",
    ]
