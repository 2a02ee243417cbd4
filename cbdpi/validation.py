"""The configuration's checks: every setting's type (OmegaConf, against the schema of
``cbdpi.config``), the ranges, choices and agreements types cannot express, and the command line
checked before Hydra creates anything, each failure one ``ConfigError`` line naming the setting."""

from __future__ import annotations

import itertools
import os
import re
import typing
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException, ValidationError

from cbdpi.algo.choices import (
    ACTOR_KINDS,
    ACTOR_UPDATES,
    ALGOS,
    BASELINE_SECTIONS,
    GREEDY_Q,
    KL_REDUCTIONS,
    ON_REJECT,
    PRECISIONS,
)
from cbdpi.config import Config
from cbdpi.errors import ConfigError
from cbdpi.run_dir import auto_resume_action, check_fresh_run_dir, check_resumable, check_unfinished


def _require(condition: bool, setting: str, message: str, value) -> None:
    if not condition:
        raise ConfigError(f"{setting}={value!r}: {message}")


def _require_layer_widths(setting: str, widths) -> None:
    sizes = list(widths)
    _require(
        len(sizes) >= 1 and all(h >= 1 for h in sizes),
        setting,
        "must be a non-empty list of positive layer widths",
        sizes,
    )


def schema_type(setting: str):
    """The type the schema gives ``setting`` (``"loss.rho"``, ``"network.critic_hidden[0]"``), or
    None where the schema does not know it."""
    annotation = Config
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", setting):
        annotation = _without_none(annotation)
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


def _without_none(annotation):
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    is_optional = len(args) == 1 and type(None) in typing.get_args(annotation)
    return args[0] if is_optional else annotation


_NOUNS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _noun(annotation) -> str | None:
    inner = _without_none(annotation)
    if inner in _NOUNS:
        noun = _NOUNS[inner]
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
    _require(not missing, missing[0] if missing else "", "must be set", "???")
    _require(0 <= cfg.seed < 2**32, "seed", "must be in [0, 2**32)", cfg.seed)
    _require(cfg.critics >= 1, "critics", "needs at least 1 critic", cfg.critics)
    rb, col, loss, upd = cfg.replay_buffer, cfg.collector, cfg.loss, cfg.schedule
    _require(rb.batch_size >= 1, "replay_buffer.batch_size", "must be >= 1", rb.batch_size)
    _require(rb.capacity >= 1, "replay_buffer.capacity", "must be >= 1", rb.capacity)
    _require(
        rb.batch_size <= rb.capacity,
        "replay_buffer.batch_size",
        f"is larger than replay_buffer.capacity={rb.capacity}: the buffer can never fill a batch",
        rb.batch_size,
    )
    where = rb.device
    _require(
        where in ("cpu", "auto") or re.fullmatch(r"cuda(:\d+)?", str(where)) is not None,
        "replay_buffer.device",
        "must be cpu, auto, cuda or cuda:N",
        where,
    )
    _require(
        not (rb.memmap and where != "cpu"),
        "replay_buffer.device",
        "a memory-mapped buffer (replay_buffer.memmap=true) lives on the host: use cpu",
        where,
    )
    _require(col.total_frames >= 1, "collector.total_frames", "must be >= 1", col.total_frames)
    _require(col.frames_per_batch >= 1, "collector.frames_per_batch", "must be >= 1", col.frames_per_batch)
    _require(col.init_random_frames >= 0, "collector.init_random_frames", "must be >= 0", col.init_random_frames)
    _require(0 < loss.alpha <= 1, "loss.alpha", "the critic learning rate of Eq. 4 must be in (0, 1]", loss.alpha)
    _require(0 < loss.actor_lambda <= 1, "loss.actor_lambda", "lambda of Eq. 5 must be in (0, 1]", loss.actor_lambda)
    _require(0 <= loss.gamma <= 1, "loss.gamma", "must be in [0, 1]", loss.gamma)
    _require(loss.rho > 0, "loss.rho", "the advantage range of the dueling head must be > 0", loss.rho)
    _require(loss.num_greedy_samples >= 1, "loss.num_greedy_samples", "must be >= 1", loss.num_greedy_samples)
    _require(loss.num_vae_samples >= 1, "loss.num_vae_samples", "must be >= 1", loss.num_vae_samples)
    _require(cfg.actor.num_candidates >= 1, "actor.num_candidates", "must be >= 1", cfg.actor.num_candidates)
    for name in ("training_iterations", "updates_per_batch"):
        _require(upd[name] >= 1, f"schedule.{name}", "must be >= 1", upd[name])
    for name in ("critic_gradient_steps", "actor_gradient_steps", "vae_gradient_steps"):
        _require(upd[name] >= 0, f"schedule.{name}", "must be >= 0", upd[name])
    for name in ("critic_lr", "actor_lr", "vae_lr"):
        _require(cfg.optim[name] > 0, f"optim.{name}", "must be > 0", cfg.optim[name])
    for name in ("critic_hidden", "actor_hidden", "vae_hidden"):
        _require_layer_widths(f"network.{name}", cfg.network[name])
    _require(cfg.network.vae_latent >= 1, "network.vae_latent", "must be >= 1", cfg.network.vae_latent)
    choices = {
        "loss.greedy_q": (loss.greedy_q, GREEDY_Q),
        "actor.on_reject": (cfg.actor.on_reject, ON_REJECT),
        "actor.kind": (cfg.actor.kind, ACTOR_KINDS),
        "schedule.actor_update": (upd.actor_update, ACTOR_UPDATES),
        "vae.kl_reduction": (cfg.vae.kl_reduction, KL_REDUCTIONS),
        "precision": (cfg.precision, PRECISIONS),
    }
    for setting, (value, allowed) in choices.items():
        _require(value in allowed, setting, f"must be one of {allowed}", value)
    clip = cfg.vae.latent_clip
    _require(clip is None or clip > 0, "vae.latent_clip", "must be null or > 0", clip)
    _require(cfg.threads is None or cfg.threads >= 1, "threads", "must be null or >= 1", cfg.threads)
    _require(
        cfg.checkpoint.interval >= 0,
        "checkpoint.interval",
        "must be >= 0 (0: only at the end)",
        cfg.checkpoint.interval,
    )
    _require(cfg.logger.log_interval >= 1, "logger.log_interval", "must be >= 1", cfg.logger.log_interval)
    backends = ("csv", "wandb", "tensorboard", "none")
    _require(cfg.logger.backend in backends, "logger.backend", f"must be one of {backends}", cfg.logger.backend)
    _require(cfg.eval.interval >= 0, "eval.interval", "must be >= 0 (0 disables evaluation)", cfg.eval.interval)
    _require(cfg.eval.episodes >= 1, "eval.episodes", "must be >= 1", cfg.eval.episodes)
    _require(cfg.algo in ALGOS, "algo", f"must be one of {ALGOS} (the config group algo=...)", cfg.algo)
    if cfg.algo in BASELINE_SECTIONS:
        name = BASELINE_SECTIONS[cfg.algo]
        _require(cfg[name] is not None, name, f"must be set for algo={cfg.algo} (conf/algo/{cfg.algo}.yaml)", None)
        _validate_baseline(name, cfg[name])
    env, num_envs = cfg.env, cfg.env.num_envs
    _require(num_envs >= 1, "env.num_envs", "must be >= 1", num_envs)
    steps = env.max_episode_steps
    _require(steps is None or steps >= 1, "env.max_episode_steps", "must be null (the env's own limit) or >= 1", steps)
    _require(col.num_collectors >= 1, "collector.num_collectors", "must be >= 1", col.num_collectors)
    per_batch = num_envs * col.num_collectors
    _require(
        col.frames_per_batch % per_batch == 0,
        "collector.frames_per_batch",
        f"must be a multiple of env.num_envs x collector.num_collectors = {per_batch} (one step of every env)",
        col.frames_per_batch,
    )
    keys = env.observation_keys
    _require(keys is None or len(keys) >= 1, "env.observation_keys", "must be null or a non-empty list", keys)
    world = env.new_world_per_episode
    _require(
        world == "auto" or isinstance(world, bool), "env.new_world_per_episode", "must be auto, true or false", world
    )


def _validate_baseline(name: str, section) -> None:
    """The ranges of a baseline's section (``sac``, ``tqc``, ``td3``, ``crossq``)."""
    keys = set(section.keys())
    _require(section.lr > 0, f"{name}.lr", "must be > 0", section.lr)
    _require(0 <= section.gamma <= 1, f"{name}.gamma", "must be in [0, 1]", section.gamma)
    _require(section.num_qvalue_nets >= 1, f"{name}.num_qvalue_nets", "must be >= 1", section.num_qvalue_nets)
    if "tau" in keys:
        _require(0 < section.tau <= 1, f"{name}.tau", "must be in (0, 1]", section.tau)
    for width in ("hidden", "actor_hidden", "critic_hidden"):
        if width in keys:
            _require_layer_widths(f"{name}.{width}", section[width])
    if "init_alpha" in keys:
        _require(section.init_alpha > 0, f"{name}.init_alpha", "must be > 0", section.init_alpha)
        _require(section.scale_lb > 0, f"{name}.scale_lb", "must be > 0", section.scale_lb)
        entropy = section.target_entropy
        _require(
            entropy == "auto" or (isinstance(entropy, int | float) and not isinstance(entropy, bool)),
            f"{name}.target_entropy",
            'must be "auto" or a number',
            entropy,
        )
    if "policy_delay" in keys:
        _require(section.policy_delay >= 1, f"{name}.policy_delay", "must be >= 1", section.policy_delay)
    if name == "tqc":
        _require(section.num_quantiles >= 1, "tqc.num_quantiles", "must be >= 1", section.num_quantiles)
        dropped = section.drop_per_net
        _require(
            0 <= dropped < section.num_quantiles,
            "tqc.drop_per_net",
            f"must be in [0, tqc.num_quantiles={section.num_quantiles}): some quantiles must stay in the target",
            dropped,
        )
    if name == "td3":
        for noise in ("exploration_noise", "policy_noise", "noise_clip"):
            _require(section[noise] >= 0, f"td3.{noise}", "must be >= 0", section[noise])
    if name == "crossq":
        betas = list(section.adam_betas)
        _require(
            len(betas) == 2 and all(0 <= b < 1 for b in betas),
            "crossq.adam_betas",
            "must be two numbers in [0, 1) (Adam's beta1, beta2)",
            betas,
        )
        _require(
            0 < section.renorm_momentum <= 1, "crossq.renorm_momentum", "must be in (0, 1]", section.renorm_momentum
        )
        _require(section.renorm_warmup >= 0, "crossq.renorm_warmup", "must be >= 0", section.renorm_warmup)


# Settings a resumed run may change: how long it runs and how it uses the machine. Anything else
# would make the resumed run a different experiment than the one its checkpoint belongs to.
RESUME_OVERRIDES = (
    "resume",
    "collector.total_frames",
    "threads",
    "compile",
    "device",
    "checkpoint.interval",
    "eval.interval",
    "eval.episodes",
)


def resume_config(cfg: Mapping, run_dir: str, overrides: list[str]):
    """The configuration of the run in ``run_dir`` (its saved ``config.yaml``), with the command
    line's ``overrides`` applied where they are in ``RESUME_OVERRIDES``; a clear error otherwise.

    The saved values are merged onto ``cfg`` (the composed configuration, typed by the schema):
    they are type-checked, and a setting the run's version of cbdpi did not have yet takes the
    value it has now."""
    given = cfg.resume
    if not os.path.isdir(run_dir):
        raise ConfigError(f"resume={given!r}: no such directory")
    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        raise ConfigError(f"resume={given!r}: this directory holds no cbdpi run (no config.yaml)")
    try:
        saved = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"resume={given!r}: config.yaml is unreadable ({str(err).splitlines()[0]})") from None
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if key.startswith("hydra"):
            continue
        if key not in RESUME_OVERRIDES:
            allowed = ", ".join(RESUME_OVERRIDES[1:])
            raise ConfigError(f"{key}: cannot change when resuming (resume={given!r}); only {allowed} can")
    try:
        resumed = OmegaConf.merge(cfg, saved)
    except OmegaConfBaseException as err:
        raise ConfigError(f"resume={given!r}: its config.yaml does not fit ({omegaconf_error_message(err)})") from None
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if key in RESUME_OVERRIDES and key != "resume":
            OmegaConf.update(resumed, key, OmegaConf.select(cfg, key))
    return resumed


# Set by train.py itself, not by the user: differs between the launches of one run.
IGNORED_DIFFERENCES = ("logger.wandb.group",)


def _flatten(node, prefix: str = "") -> dict:
    if isinstance(node, dict):
        flat = {}
        for key, value in node.items():
            flat.update(_flatten(value, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: node}


def config_differences(saved: Mapping, cfg: Mapping) -> list[str]:
    """The settings where ``cfg`` differs from a run's ``saved`` configuration, as
    ``setting=<asked> (run: <saved>)``, leaving out the ones a resume may change
    (``RESUME_OVERRIDES``) and settings the saved run's version of cbdpi did not have."""
    old = _flatten(OmegaConf.to_container(saved, resolve=True))
    new = _flatten(OmegaConf.to_container(cfg, resolve=True))
    allowed = (*RESUME_OVERRIDES, *IGNORED_DIFFERENCES)
    differences = []
    for key in sorted(old.keys() & new.keys()):
        if old[key] != new[key] and not any(key == a or key.startswith(a + ".") for a in allowed):
            differences.append(f"{key}={new[key]!r} (run: {old[key]!r})")
    return differences


def auto_resume_config(cfg: Mapping, run_dir: str) -> tuple[DictConfig, bool]:
    """``resume=auto`` in ``run_dir``: the configuration to train and whether it resumes.
    Raises ``RunFinished`` for a finished run, ``ConfigError`` naming every setting that differs
    from the run in the directory (nothing is changed then)."""
    if auto_resume_action(run_dir) == "start":
        return cfg, False
    path = os.path.join(run_dir, "config.yaml")
    try:
        saved = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"resume=auto: {path} is unreadable ({str(err).splitlines()[0]})") from None
    differences = config_differences(saved, cfg)
    if differences:
        raise ConfigError(
            f"resume=auto: the run in {run_dir} has other settings: {'; '.join(differences)}; "
            f"give this configuration another directory, or continue that run with resume={run_dir}"
        )
    check_unfinished(run_dir, OmegaConf.select(cfg, "collector.total_frames"))
    return cfg, True


def check_command_line(argv: list[str], config_dir: str, config_name: str = "config") -> None:
    """Everything about train.py's command line that can be checked without building anything,
    checked before Hydra creates a directory: the configuration of each job is composed with the
    Compose API, so OmegaConf rejects values of the wrong type against the schema; then the
    ranges (``validate_config``) and, for ``resume=``, the run it names (``resume_config``, and
    that it has a checkpoint and frames left). A ``ConfigError`` names the first setting at fault.

    Only errors about values are reported here; anything else (an unknown config group option, a
    malformed override, ``--cfg``/``--help``, ``-cp``/``-cd``) is left to Hydra itself."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    args, _ = _hydra_flags().parse_known_args(argv)
    informational = args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
    if informational or args.experimental_rerun or args.config_path or args.config_dir:
        return
    try:
        overrides = OverridesParser.create().parse_overrides(args.overrides)
    except HydraException:  # a malformed override, or another sweeper's syntax: Hydra says which
        return
    jobs = _sweep_jobs(overrides) if args.multirun else [args.overrides]
    with initialize_config_dir(config_dir=config_dir, version_base="1.3", job_name="train"):
        for job in jobs:
            _check_job(compose, config_name, job, single_run=not args.multirun)


def _hydra_flags():
    """The flags of ``@hydra.main``'s command line that decide whether train.py's check applies
    (Hydra's own parser is not public API; unknown flags are left for Hydra to judge)."""
    import argparse

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("overrides", nargs="*")
    for flags in (("--help", "-h"), ("--hydra-help",), ("--resolve",), ("--multirun", "-m")):
        parser.add_argument(*flags, action="store_true")
    parser.add_argument("--cfg", "-c")
    parser.add_argument("--package", "-p")
    parser.add_argument("--info", "-i", nargs="?", const="all")
    parser.add_argument("--shell-completion", "-sc", action="store_true")
    for flags in (("--config-path", "-cp"), ("--config-name", "-cn"), ("--config-dir", "-cd")):
        parser.add_argument(*flags)
    parser.add_argument("--experimental-rerun")
    return parser


def _sweep_jobs(overrides) -> list[list[str]]:
    """Each job's overrides of a basic sweep: the cross product of the sweep overrides' values
    (``critics=1,2 seed=0,1``: four jobs), as Hydra's basic sweeper forms them."""
    choices = []
    for override in overrides:
        if override.is_sweep_override():
            key = override.get_key_element()
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(job) for job in itertools.product(*choices)]


def command_line_values(overrides: list[str]) -> dict:
    """What each override sets, by setting, as Hydra parses it (``compile=no`` -> ``"no"``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return {o.key_or_group: o.value() for o in OverridesParser.create().parse_overrides(overrides)}


def compose_checked(compose, config_name: str, overrides: list[str]) -> DictConfig:
    """The configuration ``overrides`` compose to (``compose``: Hydra's Compose API, called inside
    its initialise context), typed by the schema on the way: a value of the wrong type, or a bool
    given as anything but true/false, is a ``ConfigError`` naming the setting. Errors that are not
    about a value (a malformed override, an unknown config group option) stay ``HydraException``s:
    the caller decides whether Hydra reports them or it stops."""
    from hydra.core.override_parser.types import Sweep
    from hydra.errors import HydraException

    given = command_line_values(overrides)
    for setting, value in given.items():
        # OmegaConf reads "no", "off", "0" or 0 as false: on the command line, only true/false mean a
        # bool. (A sweep, where no sweep is run, is Hydra's to refuse: compose says so.)
        if _without_none(schema_type(setting)) is bool and not isinstance(value, bool | Sweep):
            raise ConfigError(f"{setting}={value!r}: must be true or false")
    try:
        return compose(config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        cause = err if isinstance(err, OmegaConfBaseException) else err.__cause__
        if isinstance(cause, OmegaConfBaseException):
            raise ConfigError(omegaconf_error_message(cause, given)) from None
        raise


def _check_job(compose, config_name: str, overrides: list[str], single_run: bool = True) -> None:
    from hydra.errors import HydraException

    try:
        cfg = compose_checked(compose, config_name, overrides)
    except HydraException:
        return  # not about a value (e.g. an unknown env=...): Hydra reports it when it composes
    if cfg.resume == "auto":
        validate_config(cfg)
        if single_run and (run_dir := command_line_values(overrides).get("hydra.run.dir")) is not None:
            auto_resume_config(cfg, os.path.abspath(str(run_dir)))  # may raise RunFinished: nothing to do
    elif cfg.resume is not None:
        run_dir = os.path.abspath(cfg.resume)
        cfg = resume_config(cfg, run_dir, overrides)
        check_resumable(run_dir, cfg.collector.total_frames)
    elif single_run and (run_dir := command_line_values(overrides).get("hydra.run.dir")) is not None:
        check_fresh_run_dir(os.path.abspath(str(run_dir)))
    validate_config(cfg)
