"""The configuration's schema: Hydra structured configs, so that OmegaConf itself rejects a value
of the wrong type (``loss.num_greedy_samples=1.5``, ``replay_buffer.batch_size=big``) while
composing; and the Hydra callback that lets a rejected run remove the directories Hydra made.

The schema gives types only; the values live in ``conf/`` (``config.yaml`` extends the schema
through its defaults list: ``- base_config``). Ranges and choices that types cannot express are
checked by ``cbdpi.validation.validate_config``.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.experimental.callback import Callback
from omegaconf import MISSING, DictConfig, open_dict

from cbdpi.run_dir import LOCK_FILE


@dataclass
class EnvConfig:
    name: str = MISSING
    constructor: str = MISSING
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to the constructor as they are
    max_episode_steps: int | None = None
    num_envs: int = MISSING
    parallel: bool = MISSING
    observation_keys: list[str] | None = None
    new_world_per_episode: Any = "auto"  # "auto", true or false (OmegaConf 2.3 has no Union[str, bool])


@dataclass
class CollectorConfig:
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING
    num_collectors: int = MISSING


@dataclass
class ReplayBufferConfig:
    capacity: int = MISSING
    batch_size: int = MISSING
    memmap: bool = MISSING
    device: str = "cpu"  # cpu | auto (the run's device) | cuda | cuda:N


@dataclass
class ScheduleConfig:
    updates_per_batch: int = MISSING
    training_iterations: int = MISSING
    critic_gradient_steps: int = MISSING
    actor_gradient_steps: int = MISSING
    vae_gradient_steps: int = MISSING
    actor_update: str = MISSING


@dataclass
class OptimConfig:
    critic_lr: float = MISSING
    actor_lr: float = MISSING
    vae_lr: float = MISSING


@dataclass
class NetworkConfig:
    critic_hidden: list[int] = MISSING
    actor_hidden: list[int] = MISSING
    vae_hidden: list[int] = MISSING
    vae_latent: int = MISSING
    dueling: bool = MISSING


@dataclass
class LossConfig:
    alpha: float = MISSING
    gamma: float = MISSING
    actor_lambda: float = MISSING
    rho: float = MISSING
    num_greedy_samples: int = MISSING
    num_vae_samples: int = MISSING
    greedy_q: str = MISSING
    stabilize: bool = MISSING
    clip_actor_targets: bool = MISSING


@dataclass
class ActorConfig:
    kind: str = MISSING
    num_candidates: int = MISSING
    on_reject: str = MISSING


@dataclass
class VAEConfig:
    kl_reduction: str = MISSING
    clip_actions: bool = MISSING
    latent_clip: float | None = None


@dataclass
class WandbConfig:
    mode: str = MISSING
    project: str = MISSING
    group: str | None = None


@dataclass
class LoggerConfig:
    backend: str = MISSING
    exp_name: str = MISSING
    log_interval: int = MISSING
    wandb: WandbConfig = field(default_factory=WandbConfig)


@dataclass
class EvalConfig:
    interval: int = MISSING
    episodes: int = MISSING


@dataclass
class CheckpointConfig:
    interval: int = MISSING


@dataclass
class SACConfig:
    hidden: list[int] = MISSING
    lr: float = MISSING
    gamma: float = MISSING
    tau: float = MISSING
    init_alpha: float = MISSING
    target_entropy: Any = MISSING  # "auto" or a number (OmegaConf 2.3 has no Union[str, float])
    num_qvalue_nets: int = MISSING
    scale_lb: float = MISSING


@dataclass
class TQCConfig(SACConfig):
    num_quantiles: int = MISSING
    drop_per_net: int = MISSING  # top quantiles dropped from the pooled target, per critic


@dataclass
class TD3Config:
    hidden: list[int] = MISSING
    lr: float = MISSING
    gamma: float = MISSING
    tau: float = MISSING
    num_qvalue_nets: int = MISSING
    exploration_noise: float = MISSING  # std of the Gaussian added to actions, in half-widths of the box
    policy_noise: float = MISSING  # target policy smoothing (half-widths)
    noise_clip: float = MISSING
    policy_delay: int = MISSING


@dataclass
class CrossQConfig:
    actor_hidden: list[int] = MISSING
    critic_hidden: list[int] = MISSING
    lr: float = MISSING
    adam_betas: list[float] = MISSING
    gamma: float = MISSING
    init_alpha: float = MISSING
    target_entropy: Any = MISSING
    num_qvalue_nets: int = MISSING
    policy_delay: int = MISSING
    scale_lb: float = MISSING
    renorm_momentum: float = MISSING
    renorm_warmup: int = MISSING  # training passes of a layer before batch renormalisation starts


@dataclass
class Config:
    algo: str = MISSING  # set by the algo group (conf/algo/)
    critics: int = MISSING
    seed: int = MISSING
    compile: bool = MISSING
    threads: int | None = None
    device: str = MISSING
    precision: str = MISSING
    resume: str | None = None
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    # each baseline's section, set by its file in conf/algo/ (null for the others)
    sac: SACConfig | None = None
    tqc: TQCConfig | None = None
    td3: TD3Config | None = None
    crossq: CrossQConfig | None = None


ConfigStore.instance().store(name="base_config", node=Config)


# Hydra's bookkeeping in a run directory: what a run that was rejected at start holds, and so
# what removing it loses nothing of.
HYDRA_FILES = {"config.yaml", "hydra.yaml", "overrides.yaml"}

# directory -> the outermost directory Hydra will create for it (itself or a parent), for each
# directory of this run that did not exist before Hydra started it
_created: dict[str, str] = {}


def _note_if_new(path: str) -> None:
    path = os.path.abspath(path)
    outermost = None
    probe = path
    while not os.path.exists(probe):
        outermost, probe = probe, os.path.dirname(probe)
    if outermost is not None:
        _created.setdefault(path, outermost)


class NoteNewDirectories(Callback):
    """Hydra calls ``on_run_start`` after composing the configuration and before it creates the
    run directory: note which of the run's directories (``hydra.run.dir``, its
    ``hydra.output_subdir``) this process is about to create, for ``discard_new_directories``."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = str(config.hydra.run.dir)  # resolving caches ${now:}: Hydra then gets the same path
        _note_if_new(run_dir)
        # output_subdir reads the run's directory (train.py's hydra_subdir resolver), which Hydra
        # sets a moment later to this same value
        with open_dict(config.hydra.runtime):
            config.hydra.runtime.output_dir = os.path.abspath(run_dir)
        if config.hydra.output_subdir is not None:
            _note_if_new(os.path.join(run_dir, str(config.hydra.output_subdir)))


def discard_new_directories(run_dir: str, log_name: str) -> None:
    """Remove what Hydra created for a run rejected at start: the run directory if this process
    created it and it holds nothing but Hydra's bookkeeping (the output subdir with
    ``HYDRA_FILES``, the job's log ``log_name``, the run's lock file); else only the output subdirs this process
    created (a resumed run's ``.hydra/resume-<date>``). A directory that existed before, or that
    holds anything else, is left as it is."""
    run_dir = os.path.abspath(run_dir)
    subdirs = [path for path in _created if path.startswith(run_dir + os.sep)]
    if not all(_holds_only(path, HYDRA_FILES) for path in subdirs):
        return
    if run_dir in _created:
        created = {log_name, LOCK_FILE} | {os.path.relpath(p, run_dir).split(os.sep)[0] for p in subdirs}
        if _holds_only(run_dir, created):
            _close_file_logs(run_dir)
            shutil.rmtree(run_dir)
            _remove_empty_parents(run_dir, _created[run_dir])
        return
    for path in subdirs:
        shutil.rmtree(path)
        _remove_empty_parents(path, _created[path])


def discard_resume_subdir(run_dir: str, output_subdir: str | None) -> None:
    """Remove the ``.hydra/resume-<time>`` folder Hydra made for a multirun job that continued
    nothing (a finished run, a rejected configuration): in a multirun, Hydra makes a job's
    directories before any callback sees them, so ``discard_new_directories`` cannot know them."""
    if not output_subdir or not os.path.basename(str(output_subdir)).startswith("resume-"):
        return
    path = os.path.join(run_dir, str(output_subdir))
    if _holds_only(path, HYDRA_FILES):
        shutil.rmtree(path)


def _holds_only(path: str, names: set[str]) -> bool:
    return os.path.isdir(path) and set(os.listdir(path)) <= names


def _remove_empty_parents(path: str, outermost: str) -> None:
    while path != outermost:
        path = os.path.dirname(path)
        try:
            os.rmdir(path)  # only if empty: another run may have put something there meanwhile
        except OSError:
            return


def _close_file_logs(folder: str) -> None:
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, logging.FileHandler) and handler.baseFilename.startswith(folder + os.sep):
            root.removeHandler(handler)
            handler.close()
