"""cbdpi.analysis.runs on fabricated run directories: labels, evaluation and training curves, how
training episodes ended (per episode, or worked back from per-batch means), in-flight and
duplicated runs."""

import json
import shutil
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from cbdpi.analysis import runs as run_logs
from cbdpi.labels import run_label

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
    runs = run_logs.load_runs([runs_dir])
    assert len(runs) == 6
    assert {run.label for run in runs} == {"cbdpi", "cbdpi network.dueling=false"}
    assert "crashed/0: no evaluation returns, skipped" in capsys.readouterr().err
    assert run_label("sac", ["seed=3", "hydra/launcher=joblib", "+logger.backend=csv"]) == "sac"


def test_evaluation_returns_between_and_at_evaluations(runs_dir):
    runs = {(run.label, run.seed): run for run in run_logs.load_runs([runs_dir])}
    base = runs["cbdpi", 0]  # -1100, -900, -700, -500, -300 at 1000 ... 5000
    assert base.value_at(2500) == pytest.approx(-800.0) and base.value_at(5000) == -300.0
    assert base.value_at(999) is None and base.value_at(5001) is None
    assert base.first_step_reaching(-400) == 5000 and base.first_step_reaching(0) is None
    stopped = runs["cbdpi network.dueling=false", 2]  # -900, -700, -500, -300, then stopped at 4000
    assert stopped.frames == 4000 and stopped.value_at(5000) is None and stopped.first_step_reaching(-400) == 4000


def test_one_label_of_two_settings_is_told_apart_by_folder(tmp_path):
    # two experiments whose settings live in their files: both runs are labelled "cbdpi" by their
    # overrides, but their configs differ, so neither is taken for a copy of the other
    for folder, critics in (("cbdpi_tuned", 2), ("cbdpi_cpu", 4)):
        run_dir = tmp_path / folder / "0"
        _make_run(run_dir, "cbdpi", 0, ["+experiment=x", "seed=0"], [-100.0], 10)
        config = yaml.safe_load((run_dir / "config.yaml").read_text()) | {"critics": critics}
        (run_dir / "config.yaml").write_text(yaml.safe_dump(config))
    runs = run_logs.load_runs([tmp_path])
    assert sorted(run.label for run in runs) == ["cbdpi (cbdpi_cpu)", "cbdpi (cbdpi_tuned)"]
    # a third folder holding the first's setting: folders no longer name settings one to one, so
    # each setting is named by its digest, and the two folders of one setting share a label
    shutil.copytree(tmp_path / "cbdpi_tuned" / "0", tmp_path / "cbdpi_tuned_again" / "1")
    config = yaml.safe_load((tmp_path / "cbdpi_tuned_again" / "1" / "config.yaml").read_text()) | {"seed": 1}
    (tmp_path / "cbdpi_tuned_again" / "1" / "config.yaml").write_text(yaml.safe_dump(config))
    labels = {run.path.parent.name: run.label for run in run_logs.load_runs([tmp_path])}
    assert labels["cbdpi_tuned"] == labels["cbdpi_tuned_again"] != labels["cbdpi_cpu"]
    assert labels["cbdpi_tuned"].startswith("cbdpi (") and len(labels["cbdpi_tuned"]) == len("cbdpi (") + 12 + 1


def test_env_settings_of_an_experiment_file_make_another_run(tmp_path):
    for folder, hardcore in (("plain", False), ("hardcore", True)):
        run_dir = tmp_path / folder / "0"
        _make_run(run_dir, "cbdpi", 0, ["seed=0"], [-100.0], 10, env="BipedalWalker-v3")
        config = yaml.safe_load((run_dir / "config.yaml").read_text())
        config["env"]["kwargs"] = {"hardcore": hardcore}
        (run_dir / "config.yaml").write_text(yaml.safe_dump(config))
    assert sorted(run.label for run in run_logs.load_runs([tmp_path])) == ["cbdpi (hardcore)", "cbdpi (plain)"]


def test_no_run_found_raises_no_runs_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(run_logs.NoRunsError, match="no run directory with evaluation returns found under"):
        run_logs.load_runs([tmp_path / "empty"])


def test_a_run_and_its_copy_count_once_the_longer_kept(runs_dir, tmp_path, capsys):
    copy = tmp_path / "export" / "cbdpi" / "0"
    shutil.copytree(runs_dir / "Pendulum-v1" / "cbdpi" / "0", copy)
    summary = json.loads((copy / "summary.json").read_text())
    (copy / "summary.json").write_text(
        json.dumps(summary | {"frames": 4000, "eval_returns": summary["eval_returns"][:4]})
    )
    runs = run_logs.load_runs([copy, runs_dir])
    assert len(runs) == 6
    [seed0] = [r for r in runs if r.label == "cbdpi" and r.seed == 0]
    assert seed0.frames == 5000 and seed0.path == runs_dir / "Pendulum-v1" / "cbdpi" / "0"
    assert f"{copy}: the same run as" in capsys.readouterr().err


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
    runs = run_logs.load_runs([tmp_path])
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
    [running] = [r for r in run_logs.load_runs([in_flight]) if r.seed == 2]
    assert running.frames == 700 and running.smoothed_train_at(700, window=2) == -80
    assert running.smoothed_train_at(701, window=2) is None  # not held past where the run is


def test_a_batch_that_ended_several_episodes_counts_each_of_them(tmp_path):
    # train.py logs means over the episodes one collector batch ended, and their number
    env = "BipedalWalker-v3"
    counted = tmp_path / env / "tqc" / "0"
    _make_run(counted, "tqc", 0, ["algo=tqc"], [-100.0, -90.0], 10, env=env)
    _write_train_episodes(counted, env, [(64, -100.0), (128, -60.0), (192, -30.0)])
    # the batch to 128 ended three episodes, two of them by the env (share 2/3, as float32 logs it)
    (counted / f"cbdpi_{env}" / "scalars" / "train" / "episode_terminated.csv").write_text(
        "64,1.0\n128,0.6666666865348816\n192,0.0\n"
    )
    (counted / f"cbdpi_{env}" / "scalars" / "train" / "episodes_ended.csv").write_text("64,1\n128,3\n192,1\n")
    # a log without the number: a share of 0.5, or a mean length of 38.5, can only be two episodes
    legacy = tmp_path / env / "tqc" / "1"
    _make_run(legacy, "tqc", 1, ["algo=tqc"], [-100.0, -90.0], 10, env=env)
    config = yaml.safe_load((legacy / "config.yaml").read_text())
    (legacy / "config.yaml").write_text(yaml.safe_dump({**config, "collector": {"frames_per_batch": 64}}))
    _write_train_episodes(legacy, env, [(64, -100.0), (128, -60.0), (192, -120.0)])
    (legacy / f"cbdpi_{env}" / "scalars" / "train" / "episode_terminated.csv").write_text("64,1.0\n128,0.5\n192,1.0\n")
    (legacy / f"cbdpi_{env}" / "scalars" / "train" / "episode_length.csv").write_text("64,40.0\n128,819.5\n192,38.5\n")
    runs = {run.seed: run for run in run_logs.load_runs([tmp_path])}
    assert runs[0].episodes["step"].tolist() == [64, 128, 128, 128, 192]
    assert runs[0].episodes["return"].tolist() == [-100.0, -60.0, -60.0, -60.0, -30.0]
    assert runs[0].episodes["terminated"].tolist() == [1.0, 1.0, 1.0, 0.0, 0.0]
    assert runs[1].episodes["terminated"].tolist() == [1.0, 1.0, 0.0, 1.0, 1.0]
    assert runs[0].episodes_source == run_logs.FROM_BATCH_MEANS
    # a fall there: terminated, and at most the 264 a walker's fall can score
    assert runs[0].episodes["fell"].tolist() == [1.0, 1.0, 1.0, 0.0, 0.0]
    # the long table numbers each run's episodes one by one, beside its evaluations
    table = run_logs.long_table([runs[0]])
    assert table.loc[table.kind == "episode", "episode"].tolist() == [1, 2, 3, 4, 5]
    assert table.loc[table.kind == "eval", "return"].tolist() == [-100.0, -90.0]


def test_a_terminated_walker_episode_above_the_most_a_fall_scores_is_no_fall(tmp_path):
    # per-batch means only: the far end (terminated, 310) is no fall; -112 terminated is one
    env = "BipedalWalker-v3"
    run_dir = tmp_path / env / "tqc" / "0"
    _make_run(run_dir, "tqc", 0, ["algo=tqc"], [-100.0], 10, env=env)
    _write_train_episodes(run_dir, env, [(100, -112.0), (1400, 310.0), (3000, -40.0)])
    (run_dir / f"cbdpi_{env}" / "scalars" / "train" / "episode_terminated.csv").write_text("100,1\n1400,1\n3000,0\n")
    assert run_logs.load_run(run_dir).episodes["fell"].tolist() == [1.0, 0.0, 0.0]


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
    runs = {run.seed: run for run in run_logs.load_runs([tmp_path])}
    assert runs[0].episodes["terminated"].tolist() == [0.0, 0.0, 1.0, 1.0]
    assert runs[1].episodes["terminated"].tolist() == [0.0, 1.0]
    # an env without falls (Pendulum never terminates): no falls known
    pendulum = tmp_path / "Pendulum-v1" / "cbdpi" / "0"
    _make_run(pendulum, "cbdpi", 0, ["algo=cbdpi"], [-100.0, -90.0], 10)
    (pendulum / "config.yaml").write_text(yaml.safe_dump({**config, "env": {"name": "Pendulum-v1", **one_by_one}}))
    _write_train_episodes(pendulum, "Pendulum-v1", [(100, -50.0), (200, -40.0)])
    assert not run_logs.load_run(pendulum).falls_known and run_logs.load_run(derived).falls_known
    # several envs per collector: episode lengths cannot be read off the end steps: unknown
    config["env"]["num_envs"] = 4
    (derived / "config.yaml").write_text(yaml.safe_dump(config))
    assert run_logs.load_run(derived).episodes["terminated"].isna().all()
    # a registered Gymnasium env without its own limit in the config: the registry's (1600 steps)
    cfg = OmegaConf.create({"env": {"name": env, "constructor": "torchrl.envs.GymEnv", "max_episode_steps": None}})
    assert run_logs._time_limit(cfg) == 1600
    cfg.env.max_episode_steps = 500
    assert run_logs._time_limit(cfg) == 500


def test_a_stopped_run_has_no_wall_time_and_its_commit_from_the_newest_start(tmp_path):
    """A stopped run's summary times only its last stretch, so it is not a finished run's time; its
    commit is the one the newest start line of train.log names (the code that resumed it)."""
    finished = tmp_path / "finished"
    _make_run(finished, "sac", 0, ["algo=sac"], [-500.0, -300.0], 120.0)
    summary = json.loads((finished / "summary.json").read_text()) | {
        "updates": 40,
        "code_version": "a8dd596" + "0" * 33,
    }
    (finished / "summary.json").write_text(json.dumps(summary))
    stopped = tmp_path / "stopped"
    _make_run(stopped, "sac", 1, ["algo=sac"], [-500.0], 60.0)
    summary = json.loads((stopped / "summary.json").read_text()) | {"interrupted": True, "updates": 20, "frames": 2500}
    (stopped / "summary.json").write_text(json.dumps(summary))
    (stopped / "cbdpi_Pendulum-v1" / "scalars" / "eval").mkdir(parents=True)  # the CSV logs stand in
    (stopped / "cbdpi_Pendulum-v1" / "scalars" / "eval" / "return.csv").write_text("1000,-500.0\n")
    (stopped / "train.log").write_text("... starting: code 1111111aaaa\n... resuming: code 2bbee35b66d5+dirty\n")
    run_a = run_logs.load_run(finished)
    run_b = run_logs.load_run(stopped)
    assert (run_a.seconds, run_a.updates, run_a.commit) == (120.0, 40, "a8dd596")
    assert (run_b.seconds, run_b.updates, run_b.commit) == (None, None, "2bbee35+dirty")
    assert run_b.frames == 2500  # where it stopped, past its last evaluation (1000)


def test_a_run_is_labelled_by_its_setting_else_by_runs_yaml_which_also_gives_commit_and_cpu(tmp_path):
    old = tmp_path / "export" / "BipedalWalker-v3" / "sac" / "0"  # no label setting, no commit recorded
    _make_run(old, "sac", 0, ["algo=sac", "seed=0"], [-100.0], 10, env="BipedalWalker-v3")
    new = tmp_path / "export" / "BipedalWalker-v3" / "tqc" / "0"
    _make_run(new, "tqc", 0, ["algo=tqc"], [-50.0], 10, env="BipedalWalker-v3")
    config = yaml.safe_load((new / "config.yaml").read_text()) | {"label": "TQC (its own)"}
    (new / "config.yaml").write_text(yaml.safe_dump(config))
    folders = {"BipedalWalker-v3/sac": {"label": "SAC (paper)", "commit": "a8dd596", "cpu": "Xeon, shared"}}
    folders["BipedalWalker-v3/tqc"] = {"label": "not this one"}
    (tmp_path / "export" / "runs.yaml").write_text(yaml.safe_dump({"folders": folders}))
    runs = {run.path.parent.name: run for run in run_logs.load_runs([tmp_path / "export" / "BipedalWalker-v3"])}
    assert runs["sac"].label == "SAC (paper)" and runs["tqc"].label == "TQC (its own)"
    assert (runs["sac"].commit, runs["sac"].commit_note, runs["sac"].cpu) == (
        "a8dd596",
        run_logs.COMMIT_FROM_LOG,
        "Xeon, shared",
    )
    assert runs["tqc"].commit is None and runs["tqc"].commit_note == ""


def test_a_run_without_notes_names_the_cpu_its_summary_records_and_whether_its_core_was_shared(tmp_path):
    for seed, (name, share) in enumerate((("crowded", 0.55), ("alone", 0.97))):
        run_dir = tmp_path / "export" / "Pendulum-v1" / name / str(seed)
        _make_run(run_dir, "tqc", seed, ["algo=tqc", f"seed={seed}"], [-150.0], 10)
        summary = json.loads((run_dir / "summary.json").read_text())
        summary["machine"] = {"cpu": "AMD EPYC", "logical_cpus": 2, "threads": 1, "core_share": share}
        (run_dir / "summary.json").write_text(json.dumps(summary))
    runs = {run.path.parent.name: run for run in run_logs.load_runs([tmp_path / "export" / "Pendulum-v1"])}
    assert runs["crowded"].cpu == "AMD EPYC, shared" and runs["alone"].cpu == "AMD EPYC, own core"
