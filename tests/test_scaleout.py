"""Going wider: batched envs, collector processes, Hydra launchers, wandb sweep groups, other
TorchRL env families (DeepMind Control), devices."""

import json
import os
import signal
import subprocess
import time

import pytest
import torch
from omegaconf import OmegaConf

from cbdpi.builders import make_env
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.errors import ConfigError
from cbdpi.machine import resolve_device
from cbdpi.run import train
from cbdpi.run_lock import running_pid
from conftest import TINY as TINY_RUN
from conftest import compose_config, run_train, train_command, train_env

pytestmark = pytest.mark.slow  # launchers, collector processes, batched envs

# 40 frames, one evaluation at the end, no periodic checkpoint
TINY = [*TINY_RUN, "collector.total_frames=40", "eval.interval=40", "checkpoint.interval=0"]


def test_batched_envs_serial_and_parallel_agree(tmp_path):
    overrides = ["env=Pendulum-v1", *TINY, "env.num_envs=2", "collector.frames_per_batch=2"]
    serial = train(compose_config(overrides), str(tmp_path / "serial"))
    parallel = train(compose_config([*overrides, "env.parallel=true"]), str(tmp_path / "parallel"))
    assert serial["frames"] == parallel["frames"] == 40
    assert serial["updates"] == 11  # one update per batch of 2 frames, from frame 20 on
    assert serial["eval_returns"] == parallel["eval_returns"]  # same seeds, other processes


def test_several_collector_processes(tmp_path):
    cfg = compose_config(["env=Pendulum-v1", *TINY, "collector.num_collectors=2", "collector.frames_per_batch=2"])
    summary = train(cfg, str(tmp_path))
    assert summary["frames"] == 40 and summary["updates"] == 11 and len(summary["eval_returns"]) == 1


def test_submitit_local_runs_each_job_of_a_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    result = run_train(
        ["-m", "hydra/launcher=submitit_local", "env=Pendulum-v1", *TINY, "critics=1,2", f"hydra.sweep.dir={sweep}"],
        tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    summaries = sorted(sweep.glob("*/summary.json"))
    assert len(summaries) == 2 and all(json.loads(p.read_text())["frames"] == 40 for p in summaries)
    assert {OmegaConf.load(p.parent / "config.yaml").critics for p in summaries} == {1, 2}
    assert (sweep / ".submitit").is_dir()  # really ran through submitit


def test_the_parallel_launcher_runs_a_sweep_and_wandb_groups_it(tmp_path):
    sweep = tmp_path / "sweep"
    result = run_train(
        ["-m", "hydra/launcher=parallel", "hydra.launcher.n_jobs=2", "env=Pendulum-v1", *TINY, "seed=0,1"]
        + ["logger.backend=wandb", f"hydra.sweep.dir={sweep}"],
        tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    runs = sorted(sweep.glob("*/wandb/offline-run-*/*.wandb"))
    assert len(runs) == 2 and runs[0].name != runs[1].name  # one wandb run per job
    for run in runs:
        assert str(sweep).encode() in run.read_bytes()  # the group: the sweep's directory
    assert {OmegaConf.load(p.parent / "config.yaml").logger.wandb.group for p in sweep.glob("*/summary.json")} == {
        str(sweep)
    }


def test_deepmind_control_env_composes(tmp_path):
    pytest.importorskip("dm_control")
    cfg = compose_config(["env=cheetah-run", *TINY, "eval.interval=0"])
    env = make_env(cfg.env, 0)
    assert env.observation_spec["observation"].shape == (17,)  # position (8) + velocity (9)
    summary = train(cfg, str(tmp_path))
    assert summary["frames"] == 40 and summary["updates"] == 21


def test_devices(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda") and resolve_device("cuda:1") == torch.device("cuda:1")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(ConfigError, match="CUDA is not available"):
        resolve_device("cuda")
    with pytest.raises(ConfigError, match="only cpu and cuda"):
        resolve_device("meta")


def test_resuming_batched_envs_starts_new_episodes_with_a_warning(tmp_path):
    overrides = ["env=Pendulum-v1", *TINY, "env.num_envs=2", "collector.frames_per_batch=2", "checkpoint.interval=20"]
    run_dir = tmp_path / "run"
    result = run_train([*overrides, "collector.total_frames=20", f"hydra.run.dir={run_dir}"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    result = run_train([f"resume={run_dir}", "collector.total_frames=40"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "cannot be restored mid-episode; resuming with a new episode" in result.stderr
    assert json.loads((run_dir / "summary.json").read_text())["frames"] == 40


@pytest.mark.parametrize("algo", ["cbdpi", "sac"])
def test_an_update_and_acting_create_every_tensor_on_the_agents_device(algo):
    """The GPU path by construction: with the default device set to ``meta``, a tensor that an
    update or the actor made without naming the agent's device would land on ``meta`` and fail
    the first operation that mixes it with the agent's CPU tensors."""
    from tensordict import TensorDict
    from torchrl.envs import GymEnv, InitTracker, TransformedEnv

    from cbdpi.agent import make_cbdpi

    env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
    agent = make_cbdpi(env, ["env=Pendulum-v1", f"algo={algo}", *TINY_RUN], device="cpu")
    agent.replay_buffer.extend(env.rollout(40, break_when_any_done=False).reshape(-1))
    batch = agent.updater.sample(agent.replay_buffer)  # TorchRL's sampler is not ours to check
    observations = TensorDict({"observation": torch.randn(5, 3)}, [5])
    with torch.device("meta"):
        metrics = agent.updater.update(batch)
        action = agent.actor(observations)["action"]
    assert all(v.device.type == "cpu" for v in metrics.values())
    assert action.device.type == "cpu" and action.shape == (5, 1)


def test_preempted_submitit_jobs_continue_from_their_checkpoints(tmp_path):
    """A sweep through submitit's local executor (its own processes and requeue protocol): job 1
    gets USR2, what SLURM sends ahead of a time limit or on preemption, and is requeued by submitit
    and continues by itself; job 0 gets SIGTERM (a kill without requeue) and stops with a
    checkpoint; the same command again continues it."""
    sweep = tmp_path / "sweep"
    command = train_command(
        "-m",
        "hydra/launcher=submitit_local",
        "env=Pendulum-v1",
        *TINY,
        "collector.total_frames=200",
        "checkpoint.interval=40",
        "seed=0,1",
        "resume=auto",
        f"hydra.sweep.dir={sweep}",
    )
    jobs = {sweep / "0": signal.SIGTERM, sweep / "1": signal.SIGUSR2}
    process = subprocess.Popen(
        command, cwd=tmp_path, env=train_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 300
    while jobs:
        assert process.poll() is None and time.monotonic() < deadline, process.stderr.read().decode()[-3000:]
        for job, stop in list(jobs.items()):
            pid = running_pid(str(job))
            if pid and latest_checkpoint(str(job)) is not None:
                os.kill(pid, stop)
                del jobs[job]
        time.sleep(0.02)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode != 0  # job 0 stopped without a result

    def summary(job):
        path = job / "summary.json"
        return json.loads(path.read_text()) if path.is_file() else {}

    def running(job):
        return running_pid(str(job)) is not None

    # the requeued job 1 runs on after the sweep command ended
    while running(sweep / "0") or running(sweep / "1") or summary(sweep / "1").get("frames") != 200:
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert summary(sweep / "0")["stopped_by"] == "SIGTERM" and summary(sweep / "0")["frames"] < 200
    assert not summary(sweep / "1")["interrupted"] and any((sweep / "1" / ".hydra").glob("resume-*"))

    again = subprocess.run(command, cwd=tmp_path, env=train_env(), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert summary(sweep / "0")["frames"] == 200 and not summary(sweep / "0")["interrupted"]
    assert any((sweep / "0" / ".hydra").glob("resume-*"))  # continued, not started over
    assert summary(sweep / "1")["frames"] == 200
