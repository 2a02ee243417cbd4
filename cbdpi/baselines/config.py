"""The baselines' sections of the configuration (``sac``, ``tqc``, ``td3``, ``crossq``: each set by
its algorithm's file in ``conf/algo/``) and their ranges, next to the baselines they set. Free of
torch, like the rest of the schema (``cbdpi.config``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import MISSING

from cbdpi.errors import require, require_layer_widths

# the section of the configuration each baseline reads its settings from (conf/algo/<algo>.yaml)
BASELINE_SECTIONS = {"sac": "sac", "sac_zoo": "sac", "tqc": "tqc", "td3": "td3", "crossq": "crossq"}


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
    tuned_for: str | None = None  # the env whose tuned values conf/algo_env/ gave this section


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
    tuned_for: str | None = None  # the env whose tuned values conf/algo_env/ gave this section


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
    tuned_for: str | None = None  # the env whose tuned values conf/algo_env/ gave this section


def validate_baseline_section(name: str, section) -> None:
    """The ranges of a baseline's section (``sac``, ``tqc``, ``td3``, ``crossq``)."""
    keys = set(section.keys())
    require(section.lr > 0, f"{name}.lr", "must be > 0", section.lr)
    require(0 <= section.gamma <= 1, f"{name}.gamma", "must be in [0, 1]", section.gamma)
    require(section.num_qvalue_nets >= 1, f"{name}.num_qvalue_nets", "must be >= 1", section.num_qvalue_nets)
    if "tau" in keys:
        require(0 < section.tau <= 1, f"{name}.tau", "must be in (0, 1]", section.tau)
    for width in ("hidden", "actor_hidden", "critic_hidden"):
        if width in keys:
            require_layer_widths(f"{name}.{width}", section[width])
    if "init_alpha" in keys:
        require(section.init_alpha > 0, f"{name}.init_alpha", "must be > 0", section.init_alpha)
        require(section.scale_lb > 0, f"{name}.scale_lb", "must be > 0", section.scale_lb)
        entropy = section.target_entropy
        require(
            entropy == "auto" or (isinstance(entropy, int | float) and not isinstance(entropy, bool)),
            f"{name}.target_entropy",
            'must be "auto" or a number',
            entropy,
        )
    if "policy_delay" in keys:
        require(section.policy_delay >= 1, f"{name}.policy_delay", "must be >= 1", section.policy_delay)
    if name == "tqc":
        require(section.num_quantiles >= 1, "tqc.num_quantiles", "must be >= 1", section.num_quantiles)
        dropped = section.drop_per_net
        require(
            0 <= dropped < section.num_quantiles,
            "tqc.drop_per_net",
            f"must be in [0, tqc.num_quantiles={section.num_quantiles}): some quantiles must stay in the target",
            dropped,
        )
    if name == "td3":
        for noise in ("exploration_noise", "policy_noise", "noise_clip"):
            require(section[noise] >= 0, f"td3.{noise}", "must be >= 0", section[noise])
    if name == "crossq":
        betas = list(section.adam_betas)
        require(
            len(betas) == 2 and all(0 <= b < 1 for b in betas),
            "crossq.adam_betas",
            "must be two numbers in [0, 1) (Adam's beta1, beta2)",
            betas,
        )
        require(
            0 < section.renorm_momentum <= 1, "crossq.renorm_momentum", "must be in (0, 1]", section.renorm_momentum
        )
        require(section.renorm_warmup >= 0, "crossq.renorm_warmup", "must be >= 0", section.renorm_warmup)
