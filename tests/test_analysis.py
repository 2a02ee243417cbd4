"""cbdpi.analysis.report: rliable's statistics on hand-checkable scores, intervals said for what
they are, and the tables and figures made from run directories."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from cbdpi.analysis import report as analysis
from cbdpi.analysis.runs import load_runs

WALKER = "BipedalWalker-v3"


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


def test_paired_difference_is_the_mean_over_seeds():
    x, y = np.array([[0.0], [10.0], [-30.0]]), np.array([[0.0], [0.0], [0.0]])
    d, low, high = analysis.paired_difference(x, y, reps=500)
    assert d == pytest.approx(-20.0 / 3) and -30.0 <= low < d < high <= 10.0


def test_a_95_percent_interval_only_from_5_seeds_and_the_seeds_range_below():
    assert analysis.iqm_cell([6.0, 1.0, 2.0]) == "3 (3 seeds: 1 to 6)"  # 3 seeds: the mean, and their range
    assert analysis.iqm_cell([1.0, 2.0, 3.0, 10.0]) == "2 (4 seeds: 1 to 10)"  # 4: the mean of the middle two
    assert analysis.iqm_cell([5.0, None]) == "5 (1 seed)" and analysis.iqm_cell([None]) == "–"
    five = analysis.iqm_cell([0.0, 1.0, 2.0, 3.0, 100.0])
    assert five.startswith("2 [") and five.endswith("] (5 seeds)")
    x, y = np.array([[0.0], [10.0], [-30.0]]), np.zeros((3, 1))
    assert analysis.difference_cell(x, y) == "-7 (3 seeds: -30 to +10)"
    x5, y5 = np.arange(5.0).reshape(-1, 1), np.zeros((5, 1))
    assert analysis.difference_cell(x5, y5).startswith("+2 [")


def _run(path: Path, algo: str, seed: int, returns, episodes=(), env=WALKER, code=None, label=None):
    (path / ".hydra").mkdir(parents=True)
    config = {"algo": algo, "seed": seed, "env": {"name": env}, "schedule": {"critic_gradient_steps": 10}}
    config |= {"label": label} if label else {}
    (path / "config.yaml").write_text(yaml.safe_dump(config))
    (path / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"algo={algo}", f"seed={seed}"]))
    steps = [25_000 * (i + 1) for i in range(len(returns))]
    summary = {"eval_returns": [[s, r] for s, r in zip(steps, returns)], "frames": steps[-1], "seconds": 3600.0}
    summary |= {"updates": steps[-1], "interrupted": False, "code_version": code}
    (path / "summary.json").write_text(json.dumps(summary))
    if episodes:  # (step, return, terminated, ending) rows, as train.py's episodes.csv holds them
        log = path / f"{algo}_{env}"
        log.mkdir(parents=True)
        rows = [f"{s},{r},100,{int(t)},{e}\n" for s, r, t, e in episodes]
        (log / "episodes.csv").write_text("step,return,length,terminated,ending\n" + "".join(rows))


def tables(text: str) -> list[list[dict]]:
    """The markdown tables of ``text``, each as a list of rows (header -> cell)."""
    found, current, header = [], None, None
    for line in text.splitlines():
        if not line.startswith("|"):
            current = header = None
            continue
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if header is None:
            header, current = cells, []
            found.append(current)
        elif not set(line) <= set("|:- "):
            current.append(dict(zip(header, cells)))
    return found


def row(text: str, column: str, first: str, table: int = 0) -> dict:
    """The row whose first cell is ``first``, of the ``table``-th table that has ``column``."""
    matching = [t for t in tables(text) if t and column in t[0]]
    return next(r for r in matching[table] if next(iter(r.values())) == first)


def test_tables_give_iqm_cells_published_anchors_wall_time_and_improvement(tmp_path):
    for seed, offset in enumerate((0.0, 10.0, 20.0)):
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [100 + offset, 200 + offset], code="2bbee35" + "0" * 33)
        _run(tmp_path / "cbdpi" / str(seed), "cbdpi", seed, [-100 + offset, -50 + offset])
    (tmp_path / "runs.yaml").write_text(yaml.safe_dump({"folders": {"cbdpi": {"commit": "a8dd596", "cpu": "Xeon"}}}))
    runs = load_runs([tmp_path])
    text = analysis.format_tables(runs, {WALKER: ["cbdpi"]}, {WALKER: [25_000, 50_000]})
    tqc, cbdpi = row(text, "seeds", "tqc"), row(text, "seeds", "cbdpi")
    # 3 seeds: the IQM is their mean, with their range; 1 h for 50k steps is 2 h per 100k
    assert (tqc["25k"], tqc["50k"]) == ("110 (3 seeds: 100 to 120)", "210 (3 seeds: 200 to 220)")
    assert (tqc["h / 100k steps"], tqc["critic gradient steps / env step"], tqc["commit"]) == (
        "2.0",
        "1.00",
        "`2bbee35`",
    )
    assert cbdpi["commit"].startswith("`a8dd596` (from the experiment log") and cbdpi["CPU (core)"] == "Xeon"
    assert tqc["CPU (core)"] == "not recorded"
    assert cbdpi["critic gradient steps / env step"] == "10.00"  # an update of Algorithm 1: 10 steps of each critic
    published = row(text, "seeds", "tqc (zoo agent): published, not measured here")
    assert (published["25k"], published["50k"]) == ("–", "240")
    # every cbdpi run below every tqc run, 200 and 250 below on each seed; fewer than 5 seeds: no interval
    assert row(text, "label", "tqc", table=1)["25k"] == "0.00 (3 seeds)"
    assert row(text, "label", "tqc", table=2)["50k"] == "-250 (3 seeds: -250 to -250)"
    one_seed = [run for run in runs if run.label == "tqc" or run.seed == 0]  # 1 seed of cbdpi: nothing to compare
    assert "P(cbdpi > label): not given" in analysis.format_tables(one_seed, {WALKER: ["cbdpi"]}, {WALKER: [25_000]})


def test_the_verdict_names_the_leader_the_next_and_the_best_cbdpi_with_their_gaps(tmp_path):
    for seed in range(3):
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [100.0 + 10 * seed, 200.0 + 10 * seed])
        _run(tmp_path / "td3" / str(seed), "td3", seed, [0.0, 150.0 + 20 * seed])
        _run(tmp_path / "cbdpi" / str(seed), "cbdpi", seed, [-100.0, -60.0 + 30 * seed])
    text = analysis.format_tables(load_runs([tmp_path]), {WALKER: ["cbdpi"]}, {WALKER: [50_000]})
    # anchors.yaml's budgets are 50k and 100k: no run reached 100k, so one row
    assert [r["budget"] for r in tables(text)[0]] == ["50k"]
    verdict = row(text, "budget", "50k")
    assert verdict["leads (IQM)"] == "tqc: 210 (3 seeds: 200 to 220)"
    assert verdict["next"] == "td3: 170 (3 seeds: 150 to 190)"
    assert verdict["lead over next, seed by seed"] == "+40 (3 seeds: +30 to +50)"  # 50, 40, 30
    assert verdict["best CBDPI"] == "cbdpi: -30 (3 seeds: -60 to 0)"
    assert verdict["leader − best CBDPI, seed by seed"] == "+240 (3 seeds: +220 to +260)"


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
    steps = {WALKER: [25_000]}
    text = analysis.format_tables(runs, {WALKER: ["cbdpi"]}, steps)
    assert row(text, "label", "tqc", table=1)["25k"] == "0.00 (3 seeds)"
    assert row(text, "label", "tqc", table=2)["25k"] == "-100 (3 seeds: -100 to -100)"
    # a seed given twice, or a run without a seed: no pairing, P over every run, marked so
    assert analysis.paired_scores(cbdpi, [*tqc, dataclasses.replace(tqc[0])], 25_000) is None
    for run in cbdpi:
        run.seed = None
    assert analysis.paired_scores(cbdpi, tqc, 25_000) is None
    text = analysis.format_tables(cbdpi + tqc, {WALKER: ["cbdpi"]}, steps)
    assert row(text, "label", "tqc", table=1)["25k"] == "0.25 (3 vs 4 runs, unpaired)"
    assert row(text, "label", "tqc", table=2)["25k"] == "–"  # no seed-by-seed difference


def test_training_and_per_seed_tables_hand_computed(tmp_path, monkeypatch):
    # seed s: episodes -120, -110, -80, 20 (+10 s) ending at 100, 300, 600, 900: the first two fall,
    # the third reaches the far end (terminated, no fall), the fourth runs to the time limit;
    # window 2: -115, -95, -30 (+10 s) at 300, 600, 900
    monkeypatch.setattr(analysis, "WINDOW", 2)
    anchors = {"train_crossings": [-100.0, 0.0], "threshold": 150.0, "falls_after": 200}
    monkeypatch.setitem(analysis.ANCHORS["envs"], WALKER, anchors)
    for seed in range(3):
        episodes = [(100, -120.0 + 10 * seed, 1, "fall"), (300, -110.0 + 10 * seed, 1, "fall")]
        episodes += [(600, -80.0 + 10 * seed, 1, "far end"), (900, 20.0 + 10 * seed, 0, "time limit")]
        _run(
            tmp_path / "tqc" / str(seed), "tqc", seed, [100.0 + 10 * seed, 200.0 + 10 * seed], episodes, code="2bbee35"
        )
    text = analysis.format_tables(load_runs([tmp_path]), {WALKER: []}, {WALKER: [300, 600]})
    training = row(text, "train @ 0.3k", "tqc")
    # 3 seeds: the IQM is the mean (-115, -105, -95 and -95, -85, -75); seed 2 crosses -100 at 300,
    # seeds 0 and 1 at 600; none reaches 0; every seed evaluates >= 150 first at 50k (200, 210, 220)
    assert (training["train @ 0.3k"], training["train @ 0.6k"]) == (
        "-105 (3 seeds: -115 to -95)",
        "-85 (3 seeds: -95 to -75)",
    )
    assert training["train ≥ -100"] == "600 (300, 600, 600; 3/3)" and training["train ≥ 0"] == "– (0/3)"
    assert training["eval ≥ 150"] == "50000 (50000, 50000, 50000; 3/3)"
    # after 200: the falls at 300, of the 3 x 3 episodes that ended then
    assert training["falls after 0.2k"] == "3 of 9 (33%), 3 seeds" and training["episodes from"] == "episodes.csv"
    seed0 = [r for r in tables(text) if r and "seed" in r[0] and "falls (all episodes)" in r[0]][0][0]
    assert (seed0["seed"], seed0["train (last 2 episodes, at step)"], seed0["falls (all episodes)"]) == (
        "0",
        "-30 (900)",
        "2 of 4",
    )
    # an env none of whose episodes can fall (Pendulum never terminates): no falls columns
    _run(tmp_path / "pendulum" / "0", "tqc", 0, [-150.0], [(200, -1200.0, 0, "time limit")], "Pendulum-v1")
    text = analysis.format_tables(load_runs([tmp_path]), {}, {"Pendulum-v1": [200]})
    pendulum = text[text.index("## Pendulum-v1") :].split(f"## {WALKER}")[0]
    assert "train @ 0.2k" in pendulum and "falls" not in pendulum


def test_the_command_writes_the_tables_and_the_figures_of_runs_yaml(tmp_path, capsys, monkeypatch):
    from matplotlib.image import imread

    for seed in range(2):
        _run(tmp_path / "runs" / "td3" / str(seed), "td3", seed, [0.0, 10.0 * seed], label="TD3 (zoo)")
        _run(tmp_path / "runs" / "sac" / str(seed), "sac", seed, [5.0, 10.0 * seed])
    report = {
        WALKER: {
            "references": ["TD3 (zoo)"],
            "figures": [{"labels": ["TD3 (zoo)"]}, {"name": "sac", "labels": ["sac"]}],
        }
    }
    (tmp_path / "runs" / "runs.yaml").write_text(yaml.safe_dump({"report": report}))
    drawn = []  # (file, labels plotted) of each figure the command saves
    real_figure = analysis.env_figure

    def recording_figure(env, labels, **kwargs):
        fig = real_figure(env, labels, **kwargs)
        save = fig.savefig

        def savefig(path, **options):
            drawn.append((Path(path).name, sorted(labels)))
            save(path, **options)

        fig.savefig = savefig
        return fig

    monkeypatch.setattr(analysis, "env_figure", recording_figure)
    out = tmp_path / "out" / "peers"
    assert analysis.main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    text = Path(f"{out}.md").read_text()
    # TD3 (zoo), the one reference, is compared with sac (0 below 5 on both seeds at 25k); sac,
    # not a reference, with nothing: the label tables are the evaluation's, TD3's two and the seeds'
    label_tables = [t for t in tables(text) if t and "label" in t[0]]
    assert len(label_tables) == 4 and "seed" in label_tables[3][0]
    assert [r["label"] for r in label_tables[1]] == [r["label"] for r in label_tables[2]] == ["sac"]
    assert (label_tables[1][0]["25k"], label_tables[2][0]["25k"]) == ("0.00 (2 seeds)", "-5 (2 seeds: -5 to -5)")
    assert row(text, "budget", "50k")["best CBDPI"] == "TD3 (zoo): 5 (2 seeds: 0 to 10)"  # the reference's place
    # one figure per entry of runs.yaml's figures, each of its labels only, named by its name
    assert drawn == [(f"peers_{WALKER}.png", ["TD3 (zoo)"]), (f"peers_{WALKER}_sac.png", ["sac"])]
    for name, _ in drawn:
        image = imread(out.parent / name)  # a PNG that decodes, and not one blank colour
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100 and image.std() > 0, name
    report[WALKER]["references"] = ["TD3"]  # a label no run has: one line, exit status 2
    (tmp_path / "runs" / "runs.yaml").write_text(yaml.safe_dump({"report": report}))
    capsys.readouterr()
    assert analysis.main([str(tmp_path / "runs"), "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"cbdpi: error: runs.yaml: report of {WALKER} names labels no run has: 'TD3'\n"
    assert analysis.main([str(tmp_path / "empty"), "--out", str(out)]) == 2


def test_the_figure_plots_the_iqm_the_training_return_and_the_falls_so_far(tmp_path):
    episodes = [(100, -120.0, 1, "fall"), (1700, 300.0, 1, "far end"), (1800, -110.0, 1, "fall")]
    for seed in range(3):
        _run(tmp_path / "tqc" / str(seed), "tqc", seed, [10.0 * seed, 100.0 + 10.0 * seed], episodes)
    for seed in range(3):  # no episodes; seeds 0 and 1 evaluated to 75k, seed 2 to 50k
        _run(tmp_path / "td3" / str(seed), "td3", seed, [0.0, 1.0, 2.0][: 3 if seed < 2 else 2])
    labels = analysis.group(load_runs([tmp_path]))[WALKER]
    fig = analysis.env_figure(WALKER, labels, reps=50)
    iqm_ax, _, falls_ax = fig.axes
    (iqm,) = [line for line in iqm_ax.get_lines() if line.get_label() == "tqc (3 seeds)"]
    # 3 seeds: nothing trimmed, the IQM is the mean of 0, 10, 20 and of 100, 110, 120
    assert iqm.get_xdata().tolist() == [25_000, 50_000] and iqm.get_ydata().tolist() == pytest.approx([10.0, 110.0])
    # td3's seed 2 stops at 50k: its legend says so
    assert "td3 (3 seeds, 2 from 75k)" in [line.get_label() for line in iqm_ax.get_lines()]
    falls = falls_ax.get_lines()[0]
    at = dict(zip(falls.get_xdata().tolist(), falls.get_ydata().tolist()))
    steps = sorted(at)
    assert at[steps[0]] == 0.0 and at[max(s for s in steps if s < 1800)] == 1.0 and at[steps[-1]] == 2.0
    # an env whose episodes cannot fall (Pendulum's): no falls panel
    _run(tmp_path / "pendulum" / "0", "tqc", 0, [-150.0], [(200, -1200.0, 0, "time limit")], "Pendulum-v1")
    pendulum = analysis.env_figure("Pendulum-v1", analysis.group(load_runs([tmp_path]))["Pendulum-v1"], reps=50)
    assert len(pendulum.axes) == 2


def test_falls_are_counted_after_every_held_out_algorithms_random_warm_up():
    # a training episode of random play is no fall of the algorithm: an env's fall count starts
    # after the longest warm-up of the algorithms its experiment compares
    from omegaconf import OmegaConf

    from conftest import ROOT, compose_config

    heldout = OmegaConf.load(ROOT / "conf" / "experiment" / "heldout.yaml").hydra.sweeper.params
    for env in str(heldout.env).split(","):
        if "falls_after" not in analysis.env_anchors(env):
            continue
        warm_ups = {
            a: compose_config([f"env={env}", f"algo={a}"]).collector.init_random_frames
            for a in str(heldout.algo).split(",")
        }
        assert analysis.env_anchors(env)["falls_after"] >= max(warm_ups.values()), (env, warm_ups)
