import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from cbdpi.algo.actor import DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.vae import ConditionalVAE
from cbdpi.machine import tune_cpu, usable_cores

# Under pytest-xdist (`-n 2`), the workers share the cores: each gets its share of threads, and so
# do the train.py subprocesses it starts (OMP_NUM_THREADS), so that no two OpenMP pools fight over
# one core (that costs 10x and more). Set before torch's worker threads exist.
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    _share = max(1, usable_cores() // _WORKERS)
    if "OMP_NUM_THREADS" in os.environ:  # never more than the caller allowed
        _share = max(1, min(_share, int(os.environ["OMP_NUM_THREADS"])))
    os.environ["OMP_NUM_THREADS"] = str(_share)
    torch.set_num_threads(_share)

tune_cpu()  # as every entry point does, before torch's worker threads exist (see its docstring)


def make_loss(num_critics=3, obs_dim=5, action_dim=2, hidden=(16,), rho=4.0, compile=False, **kwargs):
    box = ActionBox(-torch.ones(action_dim), torch.ones(action_dim))
    return CBDPILoss(
        DiscriminatorNetwork(obs_dim, action_dim, list(hidden)),
        CriticEnsemble(num_critics, obs_dim, action_dim, list(hidden), rho),
        ConditionalVAE(obs_dim, box, list(hidden), latent_dim=3),
        box,
        compile=compile,
        **kwargs,
    )


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


# ------------------------------------------------------------------ train.py, end to end
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # `from train import CONFIG_DIR` in the tests


def load_benchmark(name: str):
    """The module of ``benchmarks/<name>.py`` (a script folder, not a package)."""
    if str(ROOT / "benchmarks") not in sys.path:  # the scripts import each other, as when run
        sys.path.append(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


# The real configs with everything made tiny: a run of a few seconds on 2 cores.
TINY = [
    "critics=2",
    "compile=false",
    "replay_buffer.batch_size=16",
    "collector.total_frames=60",
    "collector.init_random_frames=20",
    "schedule.critic_gradient_steps=2",
    "schedule.actor_gradient_steps=2",
    "schedule.vae_gradient_steps=2",
    "loss.num_greedy_samples=8",
    "loss.num_vae_samples=4",
    "actor.num_candidates=64",
    "network.critic_hidden=[16]",
    "network.actor_hidden=[16]",
    "network.vae_hidden=[16]",
    "eval.interval=30",
    "eval.episodes=1",
    "logger.log_interval=10",
    "checkpoint.interval=40",
]


def compose_config(overrides=()):
    """conf/config.yaml composed by Hydra with ``overrides``, as train.py would see it."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def train_command(*args) -> list[str]:
    return [sys.executable, str(ROOT / "train.py"), *args]


def train_env(**extra) -> dict:
    """The environment of a train.py subprocess: this checkout importable, wandb quiet."""
    return dict(os.environ, PYTHONPATH=str(ROOT), WANDB_SILENT="true", **extra)


def run_train(args, cwd, timeout=300, **extra_env) -> subprocess.CompletedProcess:
    """``python train.py *args`` in ``cwd``, output captured."""
    return subprocess.run(
        train_command(*args), cwd=cwd, env=train_env(**extra_env), capture_output=True, text=True, timeout=timeout
    )


def start_train(args, cwd, **popen) -> subprocess.Popen:
    """``python train.py *args`` started in ``cwd``, its stderr kept for the failure message."""
    return subprocess.Popen(
        train_command(*args), cwd=cwd, env=train_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **popen
    )


def wait_until(process: subprocess.Popen, ready, timeout: float = 300) -> None:
    """Poll ``ready()`` until it holds, failing with the process's stderr if it ends first and at
    ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not ready():
        assert process.poll() is None, process.stderr.read().decode()[-3000:]
        assert time.monotonic() < deadline
        time.sleep(0.02)


class ReachTargetEnv(EnvBase):
    """One-step task: observe a target t in [-1, 1]^2, act a, get -|a - t|^2, episode ends."""

    def __init__(self):
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(observation=Unbounded(shape=(2,)))
        self.action_spec = Bounded(low=-torch.ones(2), high=torch.ones(2), shape=(2,))
        self.reward_spec = Unbounded(shape=(1,))

    def _reset(self, tensordict=None):
        return TensorDict({"observation": torch.rand(2) * 2 - 1}, [])

    def _step(self, tensordict):
        target, action = tensordict["observation"], tensordict["action"]
        return TensorDict(
            {
                "observation": torch.rand(2) * 2 - 1,
                "reward": -(action - target).pow(2).sum().reshape(1),
                "done": torch.ones(1, dtype=torch.bool),
                "terminated": torch.ones(1, dtype=torch.bool),
            },
            [],
        )

    def _set_seed(self, seed):
        torch.manual_seed(seed)
