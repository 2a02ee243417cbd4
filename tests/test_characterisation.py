"""The characterisation's one command (benchmarks/characterisation.py) plans the steps in order,
from wherever the runs stand, without running any (--dry-run)."""

import shlex
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, load_benchmark


def planned(tmp_path, capsys, *extra):
    assert (
        load_benchmark("characterisation").main(["--checkout", str(ROOT), "--runs", str(tmp_path), "--dry-run", *extra])
        == 0
    )
    # each command as printed (shell-quoted, to be pasted), read back into its arguments
    return [shlex.split(line) for line in capsys.readouterr().out.splitlines() if "train.py" in line]


def test_every_tuning_env_is_studied_in_order_with_its_own_budget(tmp_path, capsys):
    commands = planned(tmp_path, capsys)
    envs = [next(a for a in c if a.startswith("+search=")).removeprefix("+search=cbdpi_") for c in commands]
    assert envs == [
        "Pendulum-v1",
        "InvertedPendulum-v5",
        "LunarLanderContinuous-v3",
    ]  # no follow-up before a study ends
    assert all(f"hydra.sweep.dir={tmp_path}/search_cbdpi_{env}" in c for env, c in zip(envs, commands))
    assert all(c[-2:] == ["hydra/launcher=parallel", "hydra.launcher.n_jobs=2"] for c in commands)
    assert "collector.total_frames=7500" in commands[2]
    assert not any(a.startswith("collector.total_frames") for a in commands[0] + commands[1])
    for env in envs:
        assert (ROOT / "conf" / "search" / f"cbdpi_{env}.yaml").is_file()  # a study the pinned checkout can run


def test_a_checkout_older_than_the_parallel_launcher_runs_hydras_joblib(tmp_path):
    characterisation = load_benchmark("characterisation")
    assert characterisation.launcher(ROOT) == "hydra/launcher=parallel"
    assert characterisation.launcher(tmp_path) == "hydra/launcher=joblib"  # it has no conf/hydra/launcher/parallel.yaml


def test_written_follow_ups_run_after_their_study_as_written(tmp_path, capsys):
    sweep = tmp_path / "search_cbdpi_InvertedPendulum-v5"
    sweep.mkdir()
    lines = [
        f"env=InvertedPendulum-v5 loss.greedy_q='min' seed=3,4 hydra.sweep.dir={sweep}/best_fresh_seeds hydra.sweep.subdir=seed_${{seed}}",
        f"env=InvertedPendulum-v5 loss.rho=1,3 hydra.sweep.dir={sweep}/sensitivity_loss.rho",
    ]
    (sweep / "sensitivity_arguments.txt").write_text("\n".join(lines) + "\n")
    commands = planned(tmp_path, capsys, "--env", "InvertedPendulum-v5")
    assert len(commands) == 3 and "+search=cbdpi_InvertedPendulum-v5" in commands[0]
    # Hydra's quotes and interpolations reach train.py untouched, each line one sweep
    assert commands[1][commands[1].index("-m") + 1 :][:5] == lines[0].split()
    assert commands[2][commands[2].index("-m") + 1 :][:3] == lines[1].split()


def test_a_checkout_without_train_py_is_refused_with_the_setting_named(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        load_benchmark("characterisation").main(["--checkout", str(tmp_path), "--runs", str(tmp_path)])
    assert stop.value.code == 2 and "--checkout" in capsys.readouterr().err


def test_the_held_out_runs_come_after_the_studies_from_their_own_checkouts(tmp_path, capsys):
    commands = planned(
        tmp_path, capsys, "--env", "Pendulum-v1", "--heldout-peers", str(ROOT), "--heldout-cbdpi", str(ROOT)
    )
    assert "+search=cbdpi_Pendulum-v1" in commands[0]
    peers, cbdpi, bipedal = commands[-3:]
    assert "+experiment=heldout" in peers and "hydra.sweeper.params.algo=tqc,sac_zoo" in peers
    assert "hydra.sweeper.params.algo=cbdpi" in cbdpi and f"hydra.sweep.dir={tmp_path}/heldout" in cbdpi
    # CBDPI's checkout (the rule's commit) then runs BipedalWalker-v3 to 100k with the rule
    assert "+experiment=heldout_bipedal" in bipedal and f"hydra.sweep.dir={tmp_path}/heldout_bipedal" in bipedal
    assert (ROOT / "conf" / "experiment" / "heldout.yaml").is_file()


def test_a_held_out_checkout_without_the_held_out_experiment_is_refused(tmp_path, capsys):
    (tmp_path / "train.py").write_text("")
    with pytest.raises(SystemExit) as stop:
        load_benchmark("characterisation").main(
            ["--checkout", str(ROOT), "--runs", str(tmp_path), "--heldout-peers", str(tmp_path), "--dry-run"]
        )
    assert stop.value.code == 2 and "--heldout-peers" in capsys.readouterr().err


def test_the_follow_ups_are_asked_once_with_an_envs_own_sweeps_and_none_twice(tmp_path, monkeypatch):
    characterisation = load_benchmark("characterisation")
    (tmp_path / "search_cbdpi_InvertedPendulum-v5").mkdir()
    answers = {  # what cbdpi.study prints for each ask
        "--fresh-seeds": "env=X seed=3,4 hydra.sweep.dir=/s/best_fresh_seeds",
        "--sensitivity-top": "env=X loss.rho=1,3 hydra.sweep.dir=/s/sensitivity_loss.rho\nenv=X optim.actor_lr=1,2 hydra.sweep.dir=/s/a",
        "--sensitivity": "env=X loss.rho=1,3 hydra.sweep.dir=/s/sensitivity_loss.rho",
    }
    asked = []

    def study(command, **_):
        asked.append(command[-2:])
        return subprocess.CompletedProcess(command, 0, stdout=answers[command[-2]] + "\n")

    monkeypatch.setattr(characterisation.subprocess, "run", study)
    lines = characterisation.write_followup_arguments(tmp_path, "InvertedPendulum-v5")
    assert asked == [["--fresh-seeds", "3,4,5,6,7"], ["--sensitivity-top", "2"], ["--sensitivity", "loss.rho"]]
    assert [line[-1] for line in lines] == [
        "hydra.sweep.dir=/s/best_fresh_seeds",
        "hydra.sweep.dir=/s/sensitivity_loss.rho",
        "hydra.sweep.dir=/s/a",
    ]
    assert characterisation.followup_arguments(tmp_path, "InvertedPendulum-v5") == lines  # written once, read back


def test_sigterm_ends_the_step_in_flight_and_starts_no_other(tmp_path):
    # a stand-in checkout whose "python" logs each step it is given and takes 3 s over it
    checkout = tmp_path / "checkout"
    (checkout / ".venv" / "bin").mkdir(parents=True)
    (checkout / "train.py").write_text("")
    steps = tmp_path / "steps.log"
    python = checkout / ".venv" / "bin" / "python"
    python.write_text(f'#!/bin/sh\necho "$@" >> {steps}\nsleep 3\n')
    python.chmod(0o755)
    command = [sys.executable, str(ROOT / "benchmarks" / "characterisation.py"), "--checkout", str(checkout)]
    # a session of its own, as `setsid` gives it: its SIGTERM signals that session's runs only
    driver = subprocess.Popen(
        [*command, "--runs", str(tmp_path / "runs")], start_new_session=True, stderr=subprocess.PIPE, text=True
    )
    while not steps.is_file():
        time.sleep(0.05)
    driver.send_signal(signal.SIGTERM)
    _, err = driver.communicate(timeout=60)
    assert driver.returncode == 75, err
    assert "stopping: the runs in flight save a checkpoint" in err
    (step,) = steps.read_text().splitlines()  # the Pendulum-v1 study only: no follow-up, no other env
    assert "+search=cbdpi_Pendulum-v1" in step
