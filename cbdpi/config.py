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

import hashlib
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


class Role(StrEnum):
    """What a setting is to an experiment, declared once on its schema field (``role(...)``; a
    section's role is its settings'; undeclared: ``EXPERIMENT``). Resuming, ``resume=auto`` and the
    analysis's labels all read it (``setting_role``)."""

    EXPERIMENT = "experiment"  # what the run measures: in its label, fixed for the run's life
    FIXED = "fixed"  # fixed for the run's life, but not what it measures: the seed, the label
    ADJUSTABLE = "adjustable"  # how long and on what the run runs, and how it is watched: may change on resume


def role(kind: Role, **kwargs):
    """A schema field of the role ``kind`` (``default`` or ``default_factory`` as ``field``'s)."""
    if "default_factory" not in kwargs:
        kwargs.setdefault("default", MISSING)
    return field(metadata={"role": kind}, **kwargs)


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
    total_frames: int = role(Role.ADJUSTABLE)  # a resumed run may be extended
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING
    num_collectors: int = MISSING


@dataclass
class ReplayBufferConfig:
    capacity: int = MISSING
    batch_size: int = MISSING
    memmap: bool = role(Role.ADJUSTABLE)  # where the rows live, not what they are
    device: str = role(Role.ADJUSTABLE, default="cpu")  # cpu | auto (the run's device) | cuda | cuda:N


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
    # what the analysis calls the run (null: train.py fills in cbdpi.labels.run_label)
    label: str | None = role(Role.FIXED, default=None)
    critics: int = MISSING
    seed: int = role(Role.FIXED)  # one replicate of the experiment
    compile: bool = role(Role.ADJUSTABLE)  # the same updates, compiled or not
    threads: int | None = role(Role.ADJUSTABLE, default=None)
    device: str = role(Role.ADJUSTABLE)
    precision: Precision = MISSING
    resume: str | None = role(Role.ADJUSTABLE, default=None)
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = field(default_factory=ReplayBufferConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)
    # how the run is watched and saved: how often, with how many episodes, where it logs
    logger: LoggerConfig = role(Role.ADJUSTABLE, default_factory=LoggerConfig)
    eval: EvalConfig = role(Role.ADJUSTABLE, default_factory=EvalConfig)
    checkpoint: CheckpointConfig = role(Role.ADJUSTABLE, default_factory=CheckpointConfig)
    # each baseline's section, set by its file in conf/algo/ (null for the others)
    sac: SACConfig | None = None
    tqc: TQCConfig | None = None
    td3: TD3Config | None = None
    crossq: CrossQConfig | None = None


ConfigStore.instance().store(name="base_config", node=Config)


def _output_subdir(resume, output_dir) -> str | None:
    # Hydra's record of a run's command line (conf/config.yaml's hydra.output_subdir): .hydra/ for
    # a run that starts; none for one that continues, whose own .hydra/ stays as it was and whose
    # process records its continuation itself once it is built (cbdpi.hydra_record), so a
    # continuation refused while building leaves its directory untouched
    from cbdpi.checkpoint_layout import latest_checkpoint

    continues = resume not in (None, "auto") or latest_checkpoint(str(output_dir)) is not None
    return None if continues else ".hydra"


# conf/config.yaml's resolvers: a resumed run's hydra.run.dir is the run's own directory; with
# resume=auto, the directory Hydra gives the run (hydra.run.dir, or the sweep's job directory)
OmegaConf.register_new_resolver(
    "run_dir", lambda resume, fresh: fresh if resume in (None, "auto") else resume, replace=True
)
OmegaConf.register_new_resolver("output_subdir", _output_subdir, replace=True)


def _rule(setting: str, *, _root_: DictConfig):
    from cbdpi.rule import rule_value  # the probe builds an env: imported only where a setting is derived

    return rule_value(setting, _root_)


# conf/config.yaml's ${rule:<setting>}: a setting the rule for a new env derives (cbdpi/rule.py)
OmegaConf.register_new_resolver("rule", _rule, replace=True)
# a short name for a set of overrides (an Optuna trial's directory)
OmegaConf.register_new_resolver("digest", lambda text: hashlib.sha1(str(text).encode()).hexdigest()[:12], replace=True)

# the roles of what a command line may set outside the schema: Hydra's own settings, and the grid
# an experiment file (conf/experiment/) puts a run in, whose settings are that file's own
OUTSIDE_SCHEMA_ROLES = {"hydra": Role.ADJUSTABLE, "experiment": Role.FIXED}


def setting_key(override: str) -> str:
    """The setting an override sets: ``+loss.rho=3`` -> ``loss.rho``."""
    return override.split("=", 1)[0].lstrip("+~")


def setting_role(setting: str) -> Role:
    """The role of ``setting`` (``"loss.rho"``, ``"logger.wandb.group"``, ``"hydra/launcher"``, or
    an override ``"+seed=3"``): the role declared on the nearest field of its path, else
    ``EXPERIMENT``."""
    parts = re.findall(r"[^.\[\]/]+", setting_key(setting))
    if parts and parts[0] in OUTSIDE_SCHEMA_ROLES:
        return OUTSIDE_SCHEMA_ROLES[parts[0]]
    annotation = Config
    for part in parts:
        fields = getattr(without_none(annotation), "__dataclass_fields__", None)
        if fields is None or part not in fields:
            break
        declared = fields[part].metadata.get("role")
        if declared is not None:
            return declared
        annotation = typing.get_type_hints(without_none(annotation))[part]
    return Role.EXPERIMENT


def adjustable_settings(node=Config, prefix: str = "") -> list[str]:
    """The settings a resumed run may change, as a user writes them (``logger.*`` for a section)."""
    found = []
    for name, spec in node.__dataclass_fields__.items():
        annotation = without_none(typing.get_type_hints(node)[name])
        if spec.metadata.get("role") == Role.ADJUSTABLE:
            found.append(prefix + name + (".*" if hasattr(annotation, "__dataclass_fields__") else ""))
        elif hasattr(annotation, "__dataclass_fields__"):
            found += adjustable_settings(annotation, f"{prefix}{name}.")
    return found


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


def _resolver_error(err: BaseException) -> ConfigError | None:
    """The ``ConfigError`` a resolver raised, where OmegaConf's error wraps one."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, ConfigError):
            return err
        err = err.__cause__ or err.__context__
    return None


def omegaconf_error_message(err: OmegaConfBaseException, given: Mapping | None = None) -> str:
    """OmegaConf's (multi-line) error as one line naming the setting: ``setting=value: reason``.
    ``given`` maps settings to the values the command line gave them (OmegaConf's error holds the
    converted part only, e.g. one element of a list)."""
    if (own := _resolver_error(err)) is not None:  # a resolver's own error (${rule:...}): it names its setting
        return str(own)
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
        tuned_for = cfg[name].tuned_for
        if tuned_for is not None and tuned_for != cfg.env.name:  # env.name= over another env's file
            raise ConfigError(
                f"env.name={cfg.env.name}: algo={cfg.algo} has the zoo's settings for {tuned_for} "
                f"(conf/algo_env/{cfg.algo}_{tuned_for}.yaml, picked by the env file); pick the env by its file "
                f"(env=..., conf/env/) or train with {cfg.algo}'s defaults (~algo_env)"
            )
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
