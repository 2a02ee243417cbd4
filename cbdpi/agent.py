"""Continuous BDPI from Python, configured and as fast as ``train.py``.

    from cbdpi.agent import make_cbdpi

    agent = make_cbdpi(env, ["env=Pendulum-v1"])   # conf/config.yaml + Pendulum's env file
    for data in Collector(env, agent.actor, frames_per_batch=1, total_frames=15_000):
        agent.replay_buffer.extend(data.reshape(-1))
        if agent.ready():
            agent.update()                            # one pass of Algorithm 1

``make_cbdpi`` composes the same Hydra configuration ``train.py`` runs (``conf/``, any override
``train.py`` takes) and builds the same parts with the same builders: the fast path (compiled
where a C++ compiler exists, the configured precision, glibc's malloc tuned), the actor as a
TorchRL policy, the ``CBDPILoss`` and its updater, and a replay buffer. The env is yours: any
TorchRL env with a flat ``observation`` and a bounded continuous action (``cbdpi.builders.make_env``
adds the transforms ``train.py`` uses).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase

from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater
from cbdpi.checkpoint import another_configuration, read_checkpoint
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.command_line import compose_checked
from cbdpi.config import validate_config
from cbdpi.counters import learning_begun
from cbdpi.errors import ConfigError, first_line
from cbdpi.machine import resolve_device, seed_everything, tune_cpu

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """``conf/config.yaml`` composed with ``overrides`` (``train.py``'s syntax), as train.py sees
    it: a value of the wrong type is a ``ConfigError`` with train.py's one line."""
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose_checked(compose, "config", list(overrides))


@dataclass
class CBDPIAgent:
    """The parts ``train.py`` trains, built from one configuration."""

    cfg: DictConfig
    actor: torch.nn.Module  # the acting policy (observation -> action), any TorchRL collector runs it
    loss: torch.nn.Module  # CBDPILoss (or a baseline's TorchRL loss: algo=sac, tqc, td3, crossq, sac_zoo)
    updater: object  # CBDPIUpdater (or a baseline's ActorCriticUpdater): sample(buffer), update(batch)
    replay_buffer: TensorDictReplayBuffer

    def ready(self, frames: int | None = None) -> bool:
        """Whether updates run, by train.py's rule (``cbdpi.counters.learning_begun``): the
        warm-up (``collector.init_random_frames``) is over and the buffer holds a batch.
        ``frames``: env steps collected so far (default: what the buffer holds, the same until it
        wraps around)."""
        stored = len(self.replay_buffer)
        frames = stored if frames is None else frames
        return learning_begun(frames, stored, self.cfg.collector.init_random_frames, self.updater.batch_size)

    def update(self) -> TensorDict:
        """One update on a batch sampled from ``replay_buffer`` (Algorithm 1 for CBDPI); its metrics."""
        return self.updater.update(self.updater.sample(self.replay_buffer))


def prepare_process(cfg: DictConfig) -> None:
    """What every run does before building anything, ``train.py``'s and the Python API's alike:
    the configuration's checks (a ``ConfigError`` whose one line train.py prints), the process's
    CPU settings, the seeds and the thread count."""
    validate_config(cfg)
    tune_cpu()
    seed_everything(cfg.seed, cfg.threads)


def make_cbdpi(
    env: EnvBase, overrides: Sequence[str] = (), device: str | None = None, scratch_dir: str | None = None
) -> CBDPIAgent:
    """The agent for ``env`` with the configuration ``train.py`` would run with ``overrides``
    (e.g. ``["env=Pendulum-v1", "critics=8"]``; ``env=...`` picks an env file's hyper-parameters,
    the env itself is ``env``). ``device``: default the configuration's (``auto``)."""
    cfg = compose_config(overrides)
    prepare_process(cfg)
    actor, loss = make_actor_and_loss(cfg, env, resolve_device(device or cfg.device))
    updater = make_updater(cfg, loss)
    return CBDPIAgent(cfg, actor, loss, updater, make_replay_buffer(cfg, scratch_dir))


def restore_agent(run_dir: str, *, compile: bool | None = False, with_buffer: bool = False) -> tuple[CBDPIAgent, dict]:
    """The agent of ``run_dir``'s newest usable checkpoint, rebuilt on the CPU from the run's own
    ``config.yaml``, and the checkpoint's state (frames, counters, ...). ``compile``: whether its
    updates are compiled (None: as the run was); ``with_buffer``: its replay buffer's rows too
    (else the agent's buffer is empty). A ``ConfigError`` naming the directory where it is not a
    run, holds no checkpoint, or holds one of another configuration. What a replayed evaluation
    and a benchmark of a trained state load."""
    config = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(config):
        raise ConfigError(f"{run_dir!r}: no config.yaml there: not a run directory")
    if latest_checkpoint(run_dir) is None:
        raise ConfigError(f"{run_dir!r}: no checkpoint (checkpoints/LATEST is missing)")
    cfg = OmegaConf.load(config)
    missing = [key for key in ("seed", "env", "eval.episodes") if OmegaConf.select(cfg, key) is None]
    if missing:
        raise ConfigError(f"{run_dir!r}: its config.yaml has no {', '.join(missing)}: not a cbdpi run's configuration")
    if compile is not None:
        cfg = OmegaConf.merge(cfg, {"compile": compile})
    env = make_env(cfg.env, cfg.seed, num_envs=1)  # for the specs
    try:
        actor, loss = make_actor_and_loss(cfg, env)
        updater = make_updater(cfg, loss)
        # its rows only where asked for: an empty buffer needs no room, so it is not checked for any
        replay_buffer = make_replay_buffer(cfg, None, env if with_buffer else None)
        folder, state, _ = read_checkpoint(run_dir, replay_buffer if with_buffer else None, setting=repr(run_dir))
        try:
            loss.load_state_dict(state["loss"])
            updater.load_state_dict(state["updater"])
        except (KeyError, RuntimeError, ValueError) as err:  # missing or unexpected keys, other shapes
            raise another_configuration(repr(run_dir), folder, err) from None
    except ConfigError:
        raise
    except Exception as err:  # a checkpoint of another configuration
        raise ConfigError(f"{run_dir!r}: cannot load {latest_checkpoint(run_dir)} ({first_line(err)})") from None
    finally:
        env.close()
    return CBDPIAgent(cfg, actor, loss, updater, replay_buffer), state
