"""The configuration's root: the schema (Hydra structured configs, so that OmegaConf itself
rejects a value of the wrong type or a choice that is not one, e.g. ``loss.num_greedy_samples=1.5``
or ``loss.greedy_q=max``, while composing), every choice as an Enum, and the range checks types
cannot express (``validate_config``), each failure one ``ConfigError`` line naming the setting.
The run's sections live here; each algorithm's sections, choices and ranges next to it
(``cbdpi/algo/config.py`` for CBDPI, ``cbdpi/baselines/config.py`` for the peers).

The schema gives types only; the values live in ``conf/`` (``config.yaml`` extends the schema
through its defaults list: ``- base_config``). Free of torch: ``train.py`` checks a command line
against it before torch loads (``cbdpi.command_line``).
"""

from __future__ import annotations

import re
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException, ValidationError

from cbdpi.algo.config import (
    ActorConfig,
    LossConfig,
    NetworkConfig,
    OptimConfig,
    Precision,
    ScheduleConfig,
    VAEConfig,
    validate_cbdpi_sections,
)
from cbdpi.baselines.config import (
    BASELINE_SECTIONS,
    CrossQConfig,
    SACConfig,
    TD3Config,
    TQCConfig,
    validate_baseline_section,
)
from cbdpi.errors import ConfigError, require


class LoggerBackend(StrEnum):  # logger.backend
    csv = "csv"
    wandb = "wandb"
    tensorboard = "tensorboard"
    none = "none"


ALGOS = ("cbdpi", *BASELINE_SECTIONS)  # algo: the config group conf/algo/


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
class WandbConfig:
    mode: str = MISSING
    project: str = MISSING
    group: str | None = None


@dataclass
class LoggerConfig:
    backend: LoggerBackend = MISSING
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
    keep: int = MISSING


@dataclass
class Config:
    algo: str = MISSING  # set by the algo group (conf/algo/)
    label: str | None = None  # what the analysis calls the run (null: train.py fills in cbdpi.labels.run_label)
    critics: int = MISSING
    seed: int = MISSING
    compile: bool = MISSING
    threads: int | None = None
    device: str = MISSING
    precision: Precision = MISSING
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


def schema_type(setting: str):
    """The type the schema gives ``setting`` (``"loss.rho"``, ``"network.critic_hidden[0]"``), or
    None where the schema does not know it."""
    annotation = Config
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", setting):
        annotation = without_none(annotation)
        if part.startswith("["):
            args = typing.get_args(annotation)
            annotation = args[0] if typing.get_origin(annotation) is list and args else None
        elif isinstance(annotation, type) and hasattr(annotation, "__dataclass_fields__"):
            annotation = typing.get_type_hints(annotation).get(part)
        else:
            return None
        if annotation is None:
            return None
    return annotation


def without_none(annotation):
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    is_optional = len(args) == 1 and type(None) in typing.get_args(annotation)
    return args[0] if is_optional else annotation


_NOUNS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _noun(annotation) -> str | None:
    inner = without_none(annotation)
    if inner in _NOUNS:
        noun = _NOUNS[inner]
    elif isinstance(inner, type) and issubclass(inner, Enum):
        noun = "one of " + ", ".join(member.value for member in inner)
    elif typing.get_origin(inner) is list and typing.get_args(inner):
        element = _NOUNS.get(typing.get_args(inner)[0], "values")
        noun = "a list of " + {"an integer": "integers", "a number": "numbers", "a string": "strings"}.get(
            element, element
        )
    elif typing.get_origin(inner) is dict:
        noun = "a mapping"
    else:
        return None
    return noun if inner is annotation else f"null or {noun}"


def omegaconf_error_message(err: OmegaConfBaseException, given: Mapping | None = None) -> str:
    """OmegaConf's (multi-line) error as one line naming the setting: ``setting=value: reason``.
    ``given`` maps settings to the values the command line gave them (OmegaConf's error holds the
    converted part only, e.g. one element of a list)."""
    key = err.full_key or str(err.key or "")
    setting = re.sub(r"\[\d+\]$", "", key)
    if given is not None and setting in given:
        key, value = setting, given[setting]
    elif err.value is None and err.child_node is not None:  # e.g. an interpolation that cannot resolve
        value = err.child_node._value()
    else:
        value = err.value
    if isinstance(err, ValidationError) and (noun := _noun(schema_type(key))) is not None:
        return f"{key}={value!r}: must be {noun}"
    if isinstance(err, ConfigKeyError | ConfigAttributeError):
        parent = schema_type(key.rpartition(".")[0]) if "." in key else Config
        if hasattr(parent, "__dataclass_fields__"):
            return f"{key}={value!r}: no such setting (python train.py --cfg job lists them)"
        return f"{key}={value!r}: not set yet; +{key}=... adds it"
    first_line = (err.msg or str(err)).strip().splitlines()[0]
    return f"{key}={value!r}: {first_line}"


def typed_config(cfg: Mapping) -> DictConfig:
    """``cfg`` merged onto the schema (``cbdpi.config.Config``): OmegaConf checks every type; a
    value of the wrong type or a setting that is not one is a ``ConfigError``."""
    try:
        return OmegaConf.merge(OmegaConf.structured(Config), cfg)
    except OmegaConfBaseException as err:
        if err.full_key or err.key:
            raise ConfigError(omegaconf_error_message(err)) from None
        # a section given a value that is not a mapping (sac=[]): OmegaConf names no key, each
        # setting merged alone finds it
        for key, value in cfg.items():
            try:
                OmegaConf.merge(OmegaConf.structured(Config), {key: value})
            except OmegaConfBaseException as alone:
                reason = (alone.msg or str(alone)).strip().splitlines()[0]
                raise ConfigError(f"{key}={value!r}: {reason}") from None
        raise ConfigError(omegaconf_error_message(err)) from None


def _missing_settings(node, path: str = "") -> list[str]:
    # not OmegaConf.missing_keys: it resolves interpolations, and one that reads a missing value raises
    if isinstance(node, dict):
        return [m for key, value in node.items() for m in _missing_settings(value, f"{path}.{key}" if path else key)]
    return [path] if node == "???" else []


def validate_config(cfg: Mapping) -> None:
    """Check every setting before anything is built (cheap, no env needed): the types against the
    schema (OmegaConf), then what types cannot say (ranges, choices, settings that must agree).
    A value OmegaConf cannot read (an interpolation of a setting that is not there) is a
    ``ConfigError`` naming the setting too."""
    try:
        _validate(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(omegaconf_error_message(err)) from None


def _validate(cfg: Mapping) -> None:
    cfg = typed_config(cfg)
    missing = _missing_settings(OmegaConf.to_container(cfg, resolve=False))
    require(not missing, missing[0] if missing else "", "must be set", "???")
    require(0 <= cfg.seed < 2**32, "seed", "must be in [0, 2**32)", cfg.seed)
    require(cfg.critics >= 1, "critics", "needs at least 1 critic", cfg.critics)
    rb, col = cfg.replay_buffer, cfg.collector
    require(rb.batch_size >= 1, "replay_buffer.batch_size", "must be >= 1", rb.batch_size)
    require(rb.capacity >= 1, "replay_buffer.capacity", "must be >= 1", rb.capacity)
    require(
        rb.batch_size <= rb.capacity,
        "replay_buffer.batch_size",
        f"is larger than replay_buffer.capacity={rb.capacity}: the buffer can never fill a batch",
        rb.batch_size,
    )
    where = rb.device
    require(
        where in ("cpu", "auto") or re.fullmatch(r"cuda(:\d+)?", str(where)) is not None,
        "replay_buffer.device",
        "must be cpu, auto, cuda or cuda:N",
        where,
    )
    require(
        not (rb.memmap and where != "cpu"),
        "replay_buffer.device",
        "a memory-mapped buffer (replay_buffer.memmap=true) lives on the host: use cpu",
        where,
    )
    require(col.total_frames >= 1, "collector.total_frames", "must be >= 1", col.total_frames)
    require(col.frames_per_batch >= 1, "collector.frames_per_batch", "must be >= 1", col.frames_per_batch)
    require(col.init_random_frames >= 0, "collector.init_random_frames", "must be >= 0", col.init_random_frames)
    validate_cbdpi_sections(cfg)
    require(cfg.threads is None or cfg.threads >= 1, "threads", "must be null or >= 1", cfg.threads)
    require(
        cfg.checkpoint.interval >= 0,
        "checkpoint.interval",
        "must be >= 0 (0: only at the end)",
        cfg.checkpoint.interval,
    )
    require(
        cfg.checkpoint.keep >= 1,
        "checkpoint.keep",
        "must be >= 1 (the newest checkpoint and the ones kept to fall back on)",
        cfg.checkpoint.keep,
    )
    require(cfg.logger.log_interval >= 1, "logger.log_interval", "must be >= 1", cfg.logger.log_interval)
    require(cfg.eval.interval >= 0, "eval.interval", "must be >= 0 (0 disables evaluation)", cfg.eval.interval)
    require(cfg.eval.episodes >= 1, "eval.episodes", "must be >= 1", cfg.eval.episodes)
    require(cfg.algo in ALGOS, "algo", f"must be one of {ALGOS} (the config group algo=...)", cfg.algo)
    if cfg.algo in BASELINE_SECTIONS:
        name = BASELINE_SECTIONS[cfg.algo]
        require(cfg[name] is not None, name, f"must be set for algo={cfg.algo} (conf/algo/{cfg.algo}.yaml)", None)
        validate_baseline_section(name, cfg[name])
    env, num_envs = cfg.env, cfg.env.num_envs
    require(num_envs >= 1, "env.num_envs", "must be >= 1", num_envs)
    steps = env.max_episode_steps
    require(steps is None or steps >= 1, "env.max_episode_steps", "must be null (the env's own limit) or >= 1", steps)
    require(col.num_collectors >= 1, "collector.num_collectors", "must be >= 1", col.num_collectors)
    per_batch = num_envs * col.num_collectors
    require(
        col.frames_per_batch % per_batch == 0,
        "collector.frames_per_batch",
        f"must be a multiple of env.num_envs x collector.num_collectors = {per_batch} (one step of every env)",
        col.frames_per_batch,
    )
    keys = env.observation_keys
    require(keys is None or len(keys) >= 1, "env.observation_keys", "must be null or a non-empty list", keys)
    world = env.new_world_per_episode
    require(
        world == "auto" or isinstance(world, bool), "env.new_world_per_episode", "must be auto, true or false", world
    )
