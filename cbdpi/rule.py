"""The rule for a new environment: the settings of CBDPI that depend on the env, as functions of
what a short probe of it measures (``cbdpi.probe``: sizes, reward scale, episode lengths).

A setting the rule derives defaults to ``${rule:<setting>}`` in ``conf/config.yaml``; an env file
or the command line that gives the setting wins, and ``+experiment=paper`` gives the paper's
values instead. The probe runs once per env configuration and process (2000 uniform-random steps,
seeded, so a rule's value is the same on every machine), only when a derived setting is read.

    python -m cbdpi.rule env.name=Hopper-v5     # the probe's facts and each derived setting, one JSON line

The entries live in ``conf/rule.yaml``: a probe entry is a coefficient in one of the probe's units
(``PROBE_UNITS``: rho per reward spread, ...) times the env's fact; a constant or cost entry is the
same value on every env. ``cbdpi.rule_derivation`` writes that file from the hyper-parameter
studies by docs/rule.md's procedure; docs/rule.md has the evidence for each entry and what the
studies left to the env files.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

RULE_FILE = Path(__file__).resolve().parents[1] / "conf" / "rule.yaml"


def _significant(value: float, digits: int = 2) -> float:
    """``value`` to ``digits`` significant digits: a derived setting that does not move with the
    last bits of a simulator's floats."""
    return float(f"{value:.{digits}g}")


@dataclass(frozen=True)
class ProbeUnit:
    """A setting in the probe's units: the form in which one coefficient can serve envs whose raw
    best values differ (``to_unit``: the setting's value and the env's fact to the unit;
    ``from_unit``: a coefficient and the env's fact back to the setting, rounded to 2 significant
    digits in the quantity the unit scales, so that it does not move with a simulator's last bits)."""

    name: str
    setting: str
    fact: str  # cbdpi.probe.probe_env's key
    to_unit: Callable[[float, float], float]
    from_unit: Callable[[float, float], float]


def _proportional(name: str, setting: str, fact: str) -> ProbeUnit:
    """A unit in which the setting is a multiple of the env's fact."""
    return ProbeUnit(name, setting, fact, lambda v, f: v / f, lambda u, f: _significant(u * f))


PROBE_UNITS = (
    _proportional("loss.rho / reward spread", "loss.rho", "reward_spread"),
    _proportional("warm-up / median random episode", "collector.init_random_frames", "episode_length_median"),
    ProbeUnit(  # rounded as a horizon in steps: gamma's own 2 digits would allow only 0.95-0.99's five values
        "horizon 1/(1-gamma) / time limit",
        "loss.gamma",
        "time_limit",
        lambda v, f: 1 / (1 - v) / f,
        lambda u, f: 1 - 1 / _significant(u * f),
    ),
)
UNITS = {u.name: u for u in PROBE_UNITS}


@dataclass(frozen=True)
class Derived:
    """One setting the rule gives: its value from the probe's facts, and why."""

    setting: str
    kind: str  # probe | constant | cost (conf/rule.yaml)
    reads: tuple[str, ...]  # the probe's facts it depends on (cbdpi.probe.probe_env's keys)
    value: Callable[[dict], float | int | str]
    why: str


def _probe_value(setting: str, unit: ProbeUnit, coefficient: float, bounds: Sequence[float], integer: bool):
    low, high = bounds

    def value(facts: dict) -> float | int:
        from cbdpi.errors import ConfigError

        fact = facts.get(unit.fact)
        try:
            derived = min(max(unit.from_unit(coefficient, fact), low), high)
        except (TypeError, ZeroDivisionError):  # no such fact (no episode ended in the probe, no time limit)
            raise ConfigError(
                f"env.name={facts.get('env')}: the rule derives {setting} from the probe's {unit.fact}, "
                f"which is {fact} for this env; give {setting}"
            ) from None
        return int(round(derived)) if integer else derived

    return value


def load_rule(path: Path = RULE_FILE) -> tuple[Derived, ...]:
    """The rule's entries as ``conf/rule.yaml`` gives them (docs/rule.md: how they are decided)."""
    entries = OmegaConf.to_container(OmegaConf.load(path).settings)
    rule = []
    for setting, entry in entries.items():
        why = entry["why"]
        if entry["kind"] == "probe":
            unit = UNITS[entry["unit"]]
            bounds = entry.get("bounds") or (-math.inf, math.inf)
            value = _probe_value(setting, unit, entry["value"], bounds, bool(entry.get("integer")))
            rule.append(Derived(setting, "probe", (unit.fact,), value, why))
        else:  # a constant or a cost knob: the same value on every env
            rule.append(Derived(setting, entry["kind"], (), lambda facts, v=entry["value"]: v, why))
    return tuple(rule)


RULE: tuple[Derived, ...] = load_rule()
RULED = {d.setting: d for d in RULE}


def configuration_gaps(rule_file: Path = RULE_FILE, conf: Path = RULE_FILE.parent) -> list[str]:
    """What ``conf/config.yaml`` and ``conf/experiment/paper.yaml`` (of the folder ``conf``) lack
    for the rule of ``rule_file``: a setting of the rule that config.yaml does not defer to it, a
    ``${rule:...}`` the rule does not give, a setting of the rule the paper's settings do not put
    back."""
    from cbdpi.resume import flatten

    settings = set(OmegaConf.load(rule_file).settings)
    config = flatten(OmegaConf.to_container(OmegaConf.load(conf / "config.yaml")))
    paper = OmegaConf.load(conf / "experiment" / "paper.yaml")
    deferring = {k for k, v in config.items() if isinstance(v, str) and v.startswith("${rule:")}
    gaps = [f"conf/config.yaml: {s} is not ${{rule:{s}}}" for s in sorted(settings - deferring)]
    gaps += [
        f"conf/config.yaml: ${{rule:{s}}}, which conf/rule.yaml does not give" for s in sorted(deferring - settings)
    ]
    gaps += [
        f"conf/experiment/paper.yaml: {s} not given (the paper's value)"
        for s in sorted(settings)
        if OmegaConf.select(paper, s) is None
    ]
    return gaps


def _env_key(env: DictConfig) -> str:
    return json.dumps(OmegaConf.to_container(env, resolve=True), sort_keys=True)


@lru_cache(maxsize=32)
def _facts(env_key: str) -> dict:
    from cbdpi.probe import probe_env

    return probe_env(OmegaConf.create({"env": json.loads(env_key)}))


def env_facts(env: DictConfig) -> dict:
    """The probe's facts of the env configuration ``env`` (``cfg.env``), once per process."""
    from cbdpi.errors import ConfigError

    try:
        return _facts(_env_key(env))
    except ConfigError:
        raise
    except Exception as err:  # an env that does not build or step: the setting the rule needed says so
        raise ConfigError(
            f"env.name={env.get('name')}: the rule (cbdpi/rule.py) probes the env to derive its settings, "
            f"and the probe failed ({type(err).__name__}: {err}); give the settings it derives "
            f"({', '.join(RULED)}) or +experiment=paper"
        ) from err


def rule_value(setting: str, root: DictConfig) -> float | int:
    """The value the rule gives ``setting`` for the env of the configuration ``root``."""
    from cbdpi.errors import ConfigError

    if setting not in RULED:
        raise ConfigError(f"${{rule:{setting}}}: the rule derives {', '.join(RULED)}, not {setting}")
    derived = RULED[setting]
    return derived.value(env_facts(root.env) if derived.reads else {})  # a constant probes nothing


def derived_settings(cfg: DictConfig) -> dict[str, dict]:
    """Each setting the rule derives for ``cfg``'s env: its value, the facts it read, whether
    the configuration takes it (``in_use``: false where an env file, the command line or
    ``+experiment=paper`` gives the setting), the value the configuration has, and why."""
    facts = env_facts(cfg.env)
    return {
        d.setting: {
            "value": d.value(facts),
            "facts": {name: facts[name] for name in d.reads},
            "in_use": _interpolated(cfg, d.setting),
            "configured": OmegaConf.select(cfg, d.setting),
            "why": d.why,
        }
        for d in RULE
    }


def describe_rule(cfg: DictConfig) -> str | None:
    """A run's log line of the settings the rule gave it (None where it gave none)."""
    ruled = [d for d in RULE if _interpolated(cfg, d.setting)]
    if not ruled:
        return None
    facts = env_facts(cfg.env) if any(d.reads for d in ruled) else {}
    parts = [
        f"{d.setting}={d.value(facts)} ({', '.join(f'{n} {facts[n]:.3g}' for n in d.reads) or d.kind})" for d in ruled
    ]
    return "rule for the env (cbdpi/rule.py, conf/rule.yaml): " + "; ".join(parts)


def _interpolated(cfg: DictConfig, setting: str) -> bool:
    """Whether ``setting`` is still the rule's interpolation (no file or override replaced it)."""
    parent, _, key = setting.rpartition(".")
    node = OmegaConf.select(cfg, parent) if parent else cfg
    return OmegaConf.is_interpolation(node, key) and str(OmegaConf.to_container(node)[key]).startswith("${rule:")


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from cbdpi.agent import compose_config
    from cbdpi.errors import print_json_line

    parser = argparse.ArgumentParser(prog="python -m cbdpi.rule", description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="train.py settings (env=..., env.name=...)")
    args = parser.parse_args(argv)

    def report() -> dict:
        cfg = compose_config(args.overrides)
        return {"env": cfg.env.name, "facts": env_facts(cfg.env), "settings": derived_settings(cfg)}

    return print_json_line(report)


if __name__ == "__main__":
    sys.exit(main())
