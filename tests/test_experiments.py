"""Experiments as Hydra multiruns that continue where they stopped (``resume=auto``), and the
grids of conf/experiment/."""

import itertools
import json
import os
import re
import signal
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from cbdpi.checkpoint_layout import checkpoint_frames, latest_checkpoint
from cbdpi.config import validate_config
from conftest import ROOT, TINY, compose_config, run_train, start_train, wait_until
from hydra_plugins.cbdpi_parallel import loky_workers

# the grids (an experiment file with a sweep); +experiment=paper is settings only (tests/test_rule.py)
EXPERIMENTS = sorted(
    p.stem
    for p in (ROOT / "conf" / "experiment").glob("*.yaml")
    if "sweeper" in yaml.safe_load(p.read_text()).get("hydra", {})
)


def _jobs(name: str) -> list[list[str]]:
    """Every job's overrides of an experiment: the cross product of its sweeper's params."""
    params = yaml.safe_load((ROOT / "conf" / "experiment" / f"{name}.yaml").read_text())["hydra"]["sweeper"]["params"]
    keys = list(params)
    values = [str(params[k]).split(",") for k in keys]
    return [[f"{k}={v}" for k, v in zip(keys, combo, strict=True)] for combo in itertools.product(*values)]


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_job_of_an_experiment_composes_valid_into_a_directory_of_its_own(name):
    subdirs = set()
    jobs = _jobs(name)
    assert len(jobs) >= 3
    for job in jobs:
        cfg = compose_config([f"+experiment={name}", *job])
        validate_config(cfg)
        assert cfg.resume == "auto" and cfg.threads == 1
        hydra = yaml.safe_load((ROOT / "conf" / "experiment" / f"{name}.yaml").read_text())["hydra"]["sweep"]
        assert "now:" not in hydra["dir"]  # fixed: the same command finds the same directories
        subdir = hydra["subdir"]
        for key, value in (o.split("=", 1) for o in job):
            subdir = subdir.replace("${" + key.lstrip("+") + "}", value)
        subdir = subdir.replace("${env.name}", cfg.env.name).replace("${algo}", cfg.algo)
        subdir = subdir.replace(
            "${hydra:runtime.choices.ablation}", dict(o.split("=") for o in job).get("+ablation", "")
        )
        assert "${" not in subdir, subdir
        subdirs.add(subdir)
    assert len(subdirs) == len(jobs)


def test_the_peer_experiments_run_the_zoo_settings():
    cfg = compose_config(["+experiment=peers_bipedal", "algo=tqc", "seed=0"])
    assert cfg.env.name == "BipedalWalker-v3" and cfg.collector.total_frames == 100_000
    assert cfg.tqc.lr == pytest.approx(7.3e-4) and list(cfg.tqc.hidden) == [400, 300]  # conf/algo_env/
    assert cfg.collector.init_random_frames == 10_000 and cfg.eval.interval == 5000
    assert OmegaConf.select(cfg, "sac") is None


# 2 algorithms x 2 seeds, each a few seconds; a checkpoint every 40 frames
GRID = [
    "-m",
    "algo=cbdpi,sac",
    "seed=0,1",
    "resume=auto",
    "env=Pendulum-v1",
    *TINY,
    "threads=1",
    "collector.total_frames=120",
    "hydra.sweep.subdir=${algo}/${seed}",
]
JOBS = [("cbdpi", 0), ("cbdpi", 1), ("sac", 0), ("sac", 1)]


def _logs(run: Path) -> dict:
    scalars = next(run.glob("*/scalars"))
    return {str(p.relative_to(scalars)): p.read_text() for p in sorted(scalars.rglob("*.csv")) if "perf" not in p.parts}


def _eval_returns(run: Path) -> list:
    return json.loads((run / "summary.json").read_text())["eval_returns"]


@pytest.mark.slow
def test_a_stopped_multirun_continues_where_it_stopped_and_equals_an_uninterrupted_one(tmp_path):
    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    result = run_train([*GRID, f"hydra.sweep.dir={straight}"], tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    # a multirun runs every job of the grid, each with its own settings
    configs = [OmegaConf.load(path) for path in sorted(straight.glob("*/*/config.yaml"))]
    assert sorted((c.algo, c.seed) for c in configs) == sorted(JOBS)

    second = stopped / "cbdpi" / "1"
    process = start_train([*GRID, f"hydra.sweep.dir={stopped}"], tmp_path)
    wait_until(process, lambda: latest_checkpoint(str(second)) is not None)  # the second job is midway: stop the sweep
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 75, stderr[-2000:]  # stopped with a checkpoint
    assert not (stopped / "sac").exists()
    first = stopped / "cbdpi" / "0"
    first_files = {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()}

    result = run_train([*GRID, f"hydra.sweep.dir={stopped}"], tmp_path, timeout=600)  # the same command
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"cbdpi: {first}: finished (120 of 120 frames), nothing to train" in result.stderr
    assert {p: p.stat().st_mtime_ns for p in first.rglob("*") if p.is_file()} == first_files  # untouched
    for algo, seed in JOBS:
        a, b = straight / algo / str(seed), stopped / algo / str(seed)
        assert _logs(a) == _logs(b), (algo, seed)
        assert _eval_returns(a) == _eval_returns(b), (algo, seed)
        starts = (b / "train.log").read_text().count(" - starting ")
        assert starts == 1, (algo, seed)  # trained once: the second launch of cbdpi/1 resumed it
    assert (second / "train.log").read_text().count(" - resuming ") == 1


# 5 seeds, 2 at a time: more jobs than joblib hands out ahead (2 x n_jobs), none started after a stop
PARALLEL_GRID = [
    "-m",
    "seed=0,1,2,3,4",
    "resume=auto",
    "env=Pendulum-v1",
    *TINY,
    "threads=1",
    "collector.total_frames=120",
    "hydra/launcher=parallel",
    "hydra.launcher.n_jobs=2",
    "hydra.sweep.subdir=${seed}",
]


@pytest.mark.slow
@pytest.mark.parametrize("signalled", ["the multirun", "its process group", "its workers"])
def test_a_stopped_parallel_multirun_saves_every_run_in_flight_and_starts_no_other(tmp_path, signalled):
    sweep = tmp_path / "sweep"
    process = start_train([*PARALLEL_GRID, f"hydra.sweep.dir={sweep}"], tmp_path, start_new_session=True)
    wait_until(process, lambda: all(latest_checkpoint(str(sweep / seed)) for seed in ("0", "1")))  # both midway
    if signalled == "the multirun":  # kill <pid>: the Hydra process passes it on
        process.send_signal(signal.SIGTERM)
    elif signalled == "its process group":  # a scheduler, `timeout`: the runs have it twice, theirs and passed on
        os.killpg(process.pid, signal.SIGTERM)
    else:  # a driver that signals the runs themselves (benchmarks/characterisation.py)
        for worker in loky_workers(process.pid):
            os.kill(worker, signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 75, stderr.decode()[-2000:]
    for seed in ("0", "1"):  # each saved where it stopped: nothing lost
        log = (sweep / seed / "train.log").read_text()
        stop = re.search(r"stopped by SIG(TERM|USR1) at frame (\d+) with a checkpoint", log)
        assert stop, log[-2000:]
        assert checkpoint_frames(str(sweep / seed)) == int(stop.group(2)) < 120
    assert not any((sweep / seed).exists() for seed in ("2", "3", "4"))
    if signalled != "the multirun":
        return  # continuing is the same either way

    result = run_train([*PARALLEL_GRID, f"hydra.sweep.dir={sweep}"], tmp_path, timeout=600)  # the same command
    assert result.returncode == 0, result.stderr[-3000:]
    for seed in ("0", "1", "2", "3", "4"):
        log = (sweep / seed / "train.log").read_text()
        assert log.count(" - starting ") == 1 and log.count(" - resuming ") == (seed in "01"), seed
        assert json.loads((sweep / seed / "summary.json").read_text())["frames"] == 120


@pytest.mark.slow
def test_resume_auto_on_a_finished_run_or_another_config(tmp_path):
    run = tmp_path / "run"
    args = ["env=Pendulum-v1", *TINY, "threads=1", "resume=auto", f"hydra.run.dir={run}"]
    assert run_train(args, tmp_path).returncode == 0
    files = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}

    again = run_train(args, tmp_path)
    assert again.returncode == 0
    assert again.stderr.strip().splitlines() == [
        f"cbdpi: {run}: finished (60 of 60 frames), nothing to train; pass collector.total_frames=<more> to extend it"
    ]
    other = run_train([*args, "critics=3", "loss.rho=5"], tmp_path)
    assert other.returncode == 2
    assert other.stderr.strip().splitlines() == [
        f"cbdpi: error: resume=auto: the run in {run} has other settings: critics=3 (run: 2); loss.rho=5.0 "
        f"(run: 40.0); give this configuration another directory, or continue that run with resume={run}"
    ]
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == files  # nothing changed
    label = OmegaConf.load(run / "config.yaml").label
    # the budget may grow, and how it is measured change, under the run's own label
    longer = run_train([*args, "collector.total_frames=80", "eval.episodes=2"], tmp_path)
    assert longer.returncode == 0 and json.loads((run / "summary.json").read_text())["frames"] == 80
    assert OmegaConf.load(run / "config.yaml").label == label


SEARCH = [
    "-m",
    "+search=cbdpi",
    "env=Pendulum-v1",
    *TINY,
    "threads=1",
    "collector.total_frames=160",
    "hydra.sweeper.n_jobs=1",
    "hydra.sweeper.seeds=[0,1]",
]


def study_records(sweep: Path) -> list[dict]:
    from cbdpi.study import trial_records

    records = trial_records(str(sweep))
    for path, record in zip(sorted(sweep.glob("trial_*/trial.json")), records, strict=True):
        record["dirs"] = [d.relative_to(sweep) for d in sorted(path.parent.glob("seed_*"))]
    return records


def _trials(db: Path) -> list:
    import optuna

    return optuna.load_study(study_name="cbdpi_Pendulum-v1", storage=f"sqlite:///{db}").get_trials()


@pytest.mark.slow
def test_a_stopped_study_continues_without_losing_or_repeating_a_trial(tmp_path):
    sweep = tmp_path / "study"
    process = start_train([*SEARCH, "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}"], tmp_path)
    # the first trial is midway
    wait_until(process, lambda: any(latest_checkpoint(str(d)) for d in sweep.glob("trial_*/seed_*")))
    process.kill()  # the sweeper too: its trial stays RUNNING in the study
    process.communicate(timeout=60)
    (stopped,) = [t for t in _trials(sweep / "optuna.db") if t.state.name == "RUNNING"]

    result = run_train([*SEARCH, "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}"], tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    trials = _trials(sweep / "optuna.db")
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    assert len(complete) == 2 and complete[0].params == stopped.params  # the stopped one, run to its end
    assert len({tuple(sorted(t.params.items())) for t in complete}) == 2
    assert len(list(sweep.glob("trial_*"))) == 2 and len(list(sweep.glob("trial_*/seed_*"))) == 4
    resumed = [d for d in sweep.glob("trial_*/seed_*") if " - resuming " in (d / "train.log").read_text()]
    assert len(resumed) == 1  # continued from its checkpoint, not trained again
    # each complete trial: the mean of its two seeds' objectives, and its counted cost
    for trial in complete:
        (record,) = [r for r in study_records(sweep) if r["settings"]["loss.rho"] == str(trial.params["loss.rho"])]
        seeds = [json.loads((sweep / r / "summary.json").read_text())["objective"] for r in record["dirs"]]
        assert trial.values == [pytest.approx(sum(seeds) / 2), pytest.approx(record["env_step_gflops"])]

    result = run_train([*SEARCH, "hydra.sweeper.n_trials=3", f"hydra.sweep.dir={sweep}"], tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    complete = [t for t in _trials(sweep / "optuna.db") if t.state.name == "COMPLETE"]
    assert len(complete) == 3 and len({tuple(sorted(t.params.items())) for t in complete}) == 3


def test_bipedalwalker_with_the_rule_is_evaluated_as_the_peers_runs_it_is_compared_with_were():
    cfg = compose_config(["+experiment=heldout_bipedal", "seed=0"])
    assert (cfg.env.name, cfg.algo, cfg.collector.total_frames, cfg.label) == (
        "BipedalWalker-v3",
        "cbdpi",
        100_000,
        "CBDPI (rule)",
    )
    for peer in ("tqc", "sac_zoo", "crossq", "td3"):
        ran = OmegaConf.load(ROOT / "docs" / "runs" / "BipedalWalker-v3" / peer / "0" / "config.yaml")
        assert ran.eval == cfg.eval and ran.collector.total_frames == cfg.collector.total_frames, peer
    # the env file gives CBDPI nothing: every setting the rule gives is the rule's
    from cbdpi.rule import RULED, _interpolated

    assert all(_interpolated(cfg, setting) for setting in RULED)
