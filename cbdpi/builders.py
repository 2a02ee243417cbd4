"""Small ``make_*`` builders from a Hydra config, in the style of TorchRL's sota-implementations.

``train.py`` wires them together; each is usable alone (see the README's "without train.py").
"""

from __future__ import annotations

import ctypes
import importlib
import os
import shutil
import sys

import torch
from omegaconf import OmegaConf
from torchrl.collectors import Collector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.tensor_specs import Bounded, Composite
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    EnvBase,
    InitTracker,
    RewardSum,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.utils import ExplorationType
from torchrl.record.loggers import get_logger

from cbdpi.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.box import ActionBox
from cbdpi.critics import CriticEnsemble
from cbdpi.errors import ConfigError
from cbdpi.loss import CBDPILoss
from cbdpi.schedule import CBDPIUpdater
from cbdpi.vae import ConditionalVAE


def tune_malloc() -> None:
    """Keep freed memory in glibc's heap instead of returning it to the OS after every op.

    The update allocates and frees the same large tensors thousands of times per env step; with
    glibc's defaults each free of a large block is an munmap and each allocation a page-faulting
    mmap. Same effect as ``MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1e11`` (~1.7x measured on
    eager code on a 2-core VM). No-op where glibc is absent.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_max = -1, -4  # from glibc's malloc.h
    libc.mallopt(m_trim_threshold, 100_000_000_000 if ctypes.sizeof(ctypes.c_long) == 8 else 2**31 - 1)
    libc.mallopt(m_mmap_max, 0)


def _env_constructor(path: str):
    module_name, _, attr = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ConfigError(f"env.constructor={path!r}: cannot import it ({err})") from None


def make_base_env(env_cfg, device="cpu") -> EnvBase:
    """The raw TorchRL env: ``env.constructor(env.name, **env.kwargs)`` (default ``GymEnv``)."""
    constructor = _env_constructor(env_cfg.constructor)
    kwargs = dict(env_cfg.get("kwargs") or {})
    try:
        env = constructor(env_cfg.name, device=device, **kwargs)
    except Exception as err:  # gymnasium raises several types; all mean "cannot make this env"
        first_line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ConfigError(f"env.name={env_cfg.name!r}: cannot create this environment ({first_line})") from None
    check_action_spec(env.action_spec, f"env.name={env_cfg.name!r}")
    return env


def check_action_spec(action_spec, where: str = "action_spec") -> None:
    """Continuous BDPI samples actions uniformly in a box: the action space must be one."""
    if isinstance(action_spec, Composite):
        action_spec = action_spec["action"]
    if not isinstance(action_spec, Bounded) or action_spec.domain != "continuous":
        raise ConfigError(
            f"{where}: the action space is {type(action_spec).__name__} ({action_spec.domain}); "
            "Continuous BDPI needs a bounded continuous (Box) action space"
        )
    low, high = action_spec.space.low, action_spec.space.high
    if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
        raise ConfigError(f"{where}: the action bounds are infinite; uniform actions need a bounded box")
    if len(action_spec.shape) != 1:
        raise ConfigError(f"{where}: expected a flat action vector, got shape {tuple(action_spec.shape)}")


def make_env(env_cfg, seed: int, device="cpu") -> TransformedEnv:
    """Env with TorchRL transforms: episode init flags, step counts, float32, episode returns."""
    env = TransformedEnv(
        make_base_env(env_cfg, device),
        Compose(
            InitTracker(),
            StepCounter(max_steps=env_cfg.get("max_episode_steps")),
            DoubleToFloat(),
            RewardSum(),
        ),
    )
    env.set_seed(seed)
    obs_spec = env.observation_spec.get("observation", None)
    if obs_spec is None or len(obs_spec.shape) != 1:
        raise ConfigError(
            f"env.name={env_cfg.name!r}: needs a flat vector 'observation' entry, "
            f"got {list(env.observation_spec.keys())}"
        )
    return env


def compile_available() -> bool:
    """torch.compile on CPU generates C++: it needs a compiler (CXX, c++, g++ or clang++)."""
    return bool(os.environ.get("CXX") and shutil.which(os.environ["CXX"])) or any(
        shutil.which(name) for name in ("c++", "g++", "clang++")
    )


def resolve_compile(cfg) -> bool:
    """``cfg.compile``, falling back to eager (with one warning line) where it cannot work."""
    if cfg.compile and not compile_available():
        print("cbdpi: warning: compile=true needs a C++ compiler and none was found; running eagerly", file=sys.stderr)
        return False
    return bool(cfg.compile)


def make_agent(cfg, env: EnvBase) -> tuple[DiscriminatorActor, CBDPILoss]:
    """The acting policy and the loss module (critics, shared VAE), sized from the env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec
    box = ActionBox(action_spec.space.low, action_spec.space.high)
    net = cfg.network
    actor_network = DiscriminatorNetwork(obs_dim, box.dim, list(net.actor_hidden))
    actor = DiscriminatorActor(
        actor_network, action_spec, num_candidates=cfg.actor.num_candidates, on_reject=cfg.actor.on_reject
    )
    critics = CriticEnsemble(
        cfg.critics, obs_dim, box.dim, list(net.critic_hidden), rho=cfg.loss.rho, dueling=net.dueling
    )
    vae = ConditionalVAE(
        obs_dim,
        box,
        list(net.vae_hidden),
        latent_dim=net.vae_latent,
        kl_reduction=cfg.vae.kl_reduction,
        clip_actions=cfg.vae.clip_actions,
        latent_clip=cfg.vae.latent_clip,
    )
    loss = CBDPILoss(
        actor_network,
        critics,
        vae,
        box,
        alpha=cfg.loss.alpha,
        gamma=cfg.loss.gamma,
        actor_lambda=cfg.loss.actor_lambda,
        num_greedy_samples=cfg.loss.num_greedy_samples,
        num_vae_samples=cfg.loss.num_vae_samples,
        greedy_q=cfg.loss.greedy_q,
        stabilize=cfg.loss.stabilize,
        clip_actor_targets=cfg.loss.clip_actor_targets,
        compile=resolve_compile(cfg),
    )
    return actor, loss


def make_updater(cfg, loss: CBDPILoss) -> CBDPIUpdater:
    upd, optim = cfg.schedule, cfg.optim
    return CBDPIUpdater(
        loss,
        batch_size=cfg.replay_buffer.batch_size,
        training_iterations=upd.training_iterations,
        critic_gradient_steps=upd.critic_gradient_steps,
        actor_gradient_steps=upd.actor_gradient_steps,
        vae_gradient_steps=upd.vae_gradient_steps,
        critic_lr=optim.critic_lr,
        actor_lr=optim.actor_lr,
        vae_lr=optim.vae_lr,
        actor_update=upd.actor_update,
        compile=loss.compiled,
    )


def make_collector(cfg, env: EnvBase, actor: DiscriminatorActor) -> Collector:
    """TorchRL collector running the discriminator actor (uniform random for the warm-up frames)."""
    col = cfg.collector
    return Collector(
        env,
        actor,
        frames_per_batch=col.frames_per_batch,
        total_frames=col.total_frames,
        init_random_frames=col.init_random_frames,
        exploration_type=ExplorationType.RANDOM,
    )


def make_replay_buffer(cfg, scratch_dir: str | None = None) -> TensorDictReplayBuffer:
    """Uniform replay over a lazily allocated storage (memory-mapped under ``scratch_dir`` if
    ``replay_buffer.memmap``)."""
    rb = cfg.replay_buffer
    if rb.memmap:
        storage = LazyMemmapStorage(rb.capacity, scratch_dir=os.path.join(scratch_dir or ".", "replay_buffer"))
    else:
        storage = LazyTensorStorage(rb.capacity)
    return TensorDictReplayBuffer(storage=storage)


def make_logger(cfg, log_dir: str):
    """A TorchRL logger under the run directory; wandb runs offline unless ``logger.wandb.mode``."""
    backend = cfg.logger.backend
    if backend == "none":
        return None
    kwargs = {}
    if backend == "wandb":
        wb = cfg.logger.wandb
        kwargs["wandb_kwargs"] = {
            "mode": wb.mode,  # passed to wandb.init: "offline" never touches the network
            "offline": wb.mode == "offline",
            "project": wb.project,
            "group": wb.group,
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
    return get_logger(backend, logger_name=log_dir, experiment_name=cfg.logger.exp_name, **kwargs)
