"""Small ``make_*`` builders from a Hydra config, in the style of TorchRL's sota-implementations.

``train.py`` wires them together; each is usable alone (see the README's "without train.py").
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import shutil

import gymnasium
import torch
from omegaconf import OmegaConf
from torchrl.collectors import Collector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.tensor_specs import Bounded, Composite
from torchrl.envs import (
    CatTensors,
    Compose,
    DoubleToFloat,
    EnvBase,
    EnvCreator,
    InitTracker,
    ParallelEnv,
    RewardSum,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.libs.gym import GymEnv, GymWrapper
from torchrl.envs.utils import ExplorationType
from torchrl.record.loggers import TensorboardLogger, get_logger

from cbdpi.algorithms import ALGORITHMS
from cbdpi.env_state import EpisodeReplay, NewWorldPerEpisode, carries_state_across_episodes
from cbdpi.errors import ConfigError, first_line
from cbdpi.machine import resolve_device


def _env_constructor(path: str):
    module_name, _, attr = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ConfigError(f"env.constructor={path!r}: cannot import it ({err})") from None


def make_base_env(env_cfg, device="cpu") -> EnvBase:
    """The raw TorchRL env: ``env.constructor(env.name, **env.kwargs)`` (default ``GymEnv``), or,
    where it gets a new world per episode, TorchRL's ``GymWrapper`` around
    ``NewWorldPerEpisode(gymnasium.make(env.name, **env.kwargs))``."""
    constructor = _env_constructor(env_cfg.constructor)
    kwargs = dict(env_cfg.get("kwargs") or {})
    try:
        if new_world_per_episode(env_cfg, constructor, kwargs):
            env = GymWrapper(NewWorldPerEpisode(gymnasium.make(env_cfg.name, **kwargs)), device=device)
        else:
            env = constructor(env_cfg.name, device=device, **kwargs)
    except ConfigError:
        raise
    except Exception as err:  # gymnasium raises several types; all mean "cannot make this env"
        raise ConfigError(f"env.name={env_cfg.name!r}: cannot create this environment ({first_line(err)})") from None
    check_action_spec(env.action_spec, f"env.name={env_cfg.name!r}")
    return env


def new_world_per_episode(env_cfg, constructor, kwargs: dict) -> bool:
    """``env.new_world_per_episode``: true, false, or auto: true for Gymnasium's Box2D envs unless
    they render (closing a rendering Box2D env quits pygame, which would restart every episode).
    Only a single Gymnasium env made by name (``GymEnv``) can be rebuilt at each reset."""
    setting = env_cfg.get("new_world_per_episode", "auto")  # its values: validate_config
    spec = None
    if constructor is GymEnv and "num_envs" not in kwargs:
        with contextlib.suppress(gymnasium.error.Error):
            spec = gymnasium.spec(env_cfg.name)
    if setting == "auto":
        return spec is not None and carries_state_across_episodes(spec) and kwargs.get("render_mode") is None
    if setting and spec is None:
        raise ConfigError(
            f"env.new_world_per_episode=true: env.name={env_cfg.name!r} is not a single Gymnasium env "
            "made by name (GymEnv), so it cannot be rebuilt at each reset"
        )
    return setting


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


def make_env(env_cfg, seed: int, num_envs: int | None = None) -> TransformedEnv:
    """Env with TorchRL transforms: episode init flags, step counts, float32, episode returns.

    ``env.num_envs`` > 1 batches copies of the env (``SerialEnv``, or ``ParallelEnv`` with
    ``env.parallel``: one process each); ``env.observation_keys`` concatenates several
    observation entries (e.g. DeepMind Control's ``position``/``velocity``) into ``observation``.
    """
    num_envs = env_cfg.get("num_envs", 1) if num_envs is None else num_envs
    if num_envs == 1:
        base = make_base_env(env_cfg)
    else:
        make_base_env(env_cfg).close()  # errors from this process, in one line, not from a worker
        batched = ParallelEnv if env_cfg.get("parallel", False) else SerialEnv
        base = batched(num_envs, EnvCreator(functools.partial(make_base_env, env_cfg)))
    # what exact resume needs (cbdpi/env_state.py); batched envs resume with new episodes
    transforms = [EpisodeReplay()] if num_envs == 1 else []
    observation_keys = env_cfg.get("observation_keys")
    if observation_keys:
        missing = [k for k in observation_keys if k not in base.observation_spec.keys()]
        if missing:
            raise ConfigError(
                f"env.observation_keys={list(observation_keys)}: {missing} not among the env's "
                f"observations {list(base.observation_spec.keys())}"
            )
        transforms.append(CatTensors(list(observation_keys), out_key="observation", del_keys=False))
    transforms += [InitTracker(), StepCounter(max_steps=env_cfg.get("max_episode_steps")), DoubleToFloat(), RewardSum()]
    env = TransformedEnv(base, Compose(*transforms))
    env.set_seed(seed)
    obs_spec = env.observation_spec.get("observation", None)
    if obs_spec is None or len(obs_spec.shape) - len(env.batch_size) != 1:
        raise ConfigError(
            f"env.name={env_cfg.name!r}: needs a flat vector 'observation' entry, "
            f"got {list(env.observation_spec.keys())} (list the entries to join in env.observation_keys)"
        )
    return env


def make_actor_and_loss(cfg, env: EnvBase, device: torch.device | str = "cpu") -> tuple:
    """``cfg.algo``'s acting policy and loss module, sized from the env's specs, on ``device``
    (``cbdpi.algorithms``); the rest of the pipeline (env, collector, buffer, logging,
    evaluation, checkpoints) is the same for every algorithm."""
    return ALGORITHMS[cfg.algo].make_actor_and_loss(cfg, env, device)


def make_updater(cfg, loss):
    """``cfg.algo``'s updater around ``loss``: ``sample(buffer)`` and ``update(batch) -> metrics``
    (``CBDPIUpdater``, Algorithm 1, or a peer's ``ActorCriticUpdater``)."""
    return ALGORITHMS[cfg.algo].make_updater(cfg, loss)


def make_collector(cfg, env: EnvBase, actor, device: torch.device | str = "cpu") -> Collector:
    """TorchRL collector running the actor (uniform random for the warm-up frames), for the
    run's whole budget: a continued run sets how far it has got through the collector's own
    ``load_state_dict`` (``cbdpi.collector_state``). ``collector.num_collectors`` > 1 runs that
    many collector processes (TorchRL's process backend), each with its own env copies,
    synchronously."""
    col = cfg.collector
    options = dict(
        frames_per_batch=col.frames_per_batch,
        total_frames=col.total_frames,
        init_random_frames=col.init_random_frames,
        exploration_type=ExplorationType.RANDOM,
    )
    if torch.device(device).type != "cpu":
        # the env steps on the host; what the collector stores goes where the buffer lives
        storing = buffer_device(cfg, device)
        options.update(policy_device=device, env_device="cpu", storing_device=storing)
    if col.num_collectors == 1:
        return Collector(env, actor, **options)
    env_factory = EnvCreator(functools.partial(make_env, cfg.env, cfg.seed))
    collector = Collector(env_factory, actor, num_collectors=col.num_collectors, sync=True, **options)
    collector.set_seed(cfg.seed)  # distinct seeds per process
    return collector


def replay_buffer_bytes(env: EnvBase, capacity: int) -> int:
    """Memory a full buffer takes: one transition of ``env`` (with its ``next`` entries) x capacity."""
    transition = env.fake_tensordict()
    size = sum(t.element_size() * t.numel() for t in transition.values(True, True) if isinstance(t, torch.Tensor))
    return int(size / max(1, env.batch_size.numel()) * capacity)


def available_memory() -> int | None:
    """Bytes of memory available to a new process (``MemAvailable``), None where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def buffer_device(cfg, device: torch.device | str = "cpu") -> torch.device:
    """Where the replay buffer's storage lives: ``replay_buffer.device`` (``cpu``, the default;
    ``auto``: the run's device, so that on a GPU neither storing nor sampling copies a batch
    between host and device)."""
    setting = cfg.replay_buffer.get("device", "cpu") or "cpu"
    return torch.device(device) if setting == "auto" else resolve_device(setting)


def check_buffer_fits(cfg, env: EnvBase, device: torch.device | str = "cpu", scratch_dir: str | None = None) -> None:
    """That a full buffer fits in the memory (or the disk under ``scratch_dir``, for memmap) this
    machine has: a clear error at start, not an OOM kill hours later. (A buffer on a GPU is
    checked against the GPU's free memory.)"""
    rb = cfg.replay_buffer
    storage_device = buffer_device(cfg, device)
    need = replay_buffer_bytes(env, rb.capacity)
    if rb.memmap:
        have, what = shutil.disk_usage(_existing(scratch_dir or ".")).free, "free disk space"
    elif storage_device.type == "cuda":
        have, what = torch.cuda.mem_get_info(storage_device)[0], f"free memory on {storage_device}"
    else:
        have, what = available_memory(), "available memory"
    if have is not None and need > 0.8 * have:
        hint = "lower it" + ("" if rb.memmap else " or set replay_buffer.memmap=true (disk storage)")
        raise ConfigError(
            f"replay_buffer.capacity={rb.capacity}: a full buffer needs {need / 2**30:.1f} GiB "
            f"and this machine has {have / 2**30:.1f} GiB of {what}; {hint}"
        )


def _existing(path: str) -> str:
    path = os.path.abspath(path)
    while not os.path.exists(path):
        path = os.path.dirname(path)
    return path


def check_buildable(cfg) -> None:
    """What building a run of ``cfg`` would refuse, found without building it: the device, the env
    (its spaces and observation entries) and the room a full replay buffer needs.
    ``train.py`` checks this before Hydra creates the run's directory."""
    device = resolve_device(cfg.device)
    env = make_env(cfg.env, cfg.seed, num_envs=1)
    try:
        check_buffer_fits(cfg, env, device)
    finally:
        env.close()


def make_replay_buffer(
    cfg, scratch_dir: str | None = None, env: EnvBase | None = None, device: torch.device | str = "cpu"
) -> TensorDictReplayBuffer:
    """Uniform replay over a lazily allocated storage (memory-mapped under ``scratch_dir`` if
    ``replay_buffer.memmap``; on ``buffer_device(cfg, device)`` otherwise). Given ``env``, first
    checks that a full buffer fits (``check_buffer_fits``)."""
    rb = cfg.replay_buffer
    if env is not None:
        check_buffer_fits(cfg, env, device, scratch_dir)
    if rb.memmap:
        storage = LazyMemmapStorage(rb.capacity, scratch_dir=os.path.join(scratch_dir or ".", "replay_buffer"))
    else:
        storage = LazyTensorStorage(rb.capacity, device=buffer_device(cfg, device))
    return TensorDictReplayBuffer(storage=storage)


class ResumedTensorboardLogger(TensorboardLogger):
    """TorchRL's TensorBoard logger with ``SummaryWriter``'s ``purge_step``: TensorBoard then hides
    the events of the run's earlier event files at that step and after, which a stopped run wrote
    after the checkpoint a resumed run continues from."""

    def __init__(self, exp_name: str, log_dir: str, purge_step: int):
        self.purge_step = purge_step  # before the base class creates the writer
        super().__init__(exp_name=exp_name, log_dir=log_dir)

    def _create_experiment(self):
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=self.purge_step)


def make_logger(cfg, log_dir: str, wandb_id: str | None = None, resume_frames: int | None = None):
    """A TorchRL logger under the run directory; wandb runs offline unless ``logger.wandb.mode``.

    ``wandb_id``, ``resume_frames``: the wandb run a resumed run continues and the frame of the
    checkpoint it continues from. Each step is then logged once: what the stopped run logged after
    that frame is dropped (CSV: ``cbdpi.checkpoint.rewind_csv_logs``), hidden by TensorBoard
    (``purge_step``) or rewound by wandb (``resume_from``: its history keeps the steps up to that
    frame; wandb's step is the frame, ``cbdpi.hooks.Logging``)."""
    backend = cfg.logger.backend
    if backend == "none":
        return None
    if backend == "tensorboard" and resume_frames is not None:
        return ResumedTensorboardLogger(cfg.logger.exp_name, log_dir, purge_step=resume_frames + 1)
    kwargs = {}
    if backend == "wandb":
        wb = cfg.logger.wandb
        kwargs["wandb_kwargs"] = {
            "mode": wb.mode,  # passed to wandb.init: "offline" never touches the network
            "offline": wb.mode == "offline",
            "project": wb.project,
            "group": wb.group,  # train.py sets it to the sweep's directory for multirun jobs
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
        if wandb_id is not None and resume_frames is not None:
            kwargs["wandb_kwargs"].update(id=wandb_id, resume=None, resume_from=f"{wandb_id}?_step={resume_frames}")
        elif wandb_id is not None:
            kwargs["wandb_kwargs"].update(id=wandb_id, resume="allow")
    return get_logger(backend, logger_name=log_dir, experiment_name=cfg.logger.exp_name, **kwargs)
