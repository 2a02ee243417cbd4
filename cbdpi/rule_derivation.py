"""How the hyper-parameter studies complete the rule for a new env: docs/rule.md's procedure,
fixed before the studies ended, as code, so that the rule follows from their numbers rather than
from a reading of them.

    python -m cbdpi.rule_derivation docs/runs/studies/cbdpi_Pendulum-v1 docs/runs/studies/cbdpi_<env> ...
    python -m cbdpi.rule_derivation ... --json     # one JSON line instead of the markdown table

Per searched setting, in this order (each study's best trial, its seeds' range, its Pareto front
and sensitivity curves; the probe's facts of each study's env):

1. a **constant** where the envs agree: positive numbers whose best values lie within
   ``RAW_AGREEMENT`` of each other, a categorical setting whose best choice is the same, or a
   setting whose sensitivity curves stay within the best trial's seed range on every env where
   it was swept. Its value: the geometric mean of the best values to one significant digit (a
   categorical setting: the choice most studies share);
2. **derived from the probe** where the best values agree within ``PROBE_AGREEMENT`` in one of the
   probe's units (``cbdpi.rule.PROBE_UNITS``): the unit's geometric mean times the env's fact,
   held within the searched range;
3. the **cost knobs**: per env, the cheapest Pareto point whose return lies within the best trial's
   seed range; knob by knob the largest of the envs' values;
4. **left to the env files** otherwise, with the paper's value as the default.

``loss.rho`` keeps its probe entry (2.5 reward spreads, at least 4) unless a study puts its best rho
outside ``RHO_SPREADS`` reward spreads on an env whose spread is not 0; then it goes through 1-4.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from cbdpi.rule import PROBE_UNITS
from cbdpi.study import _number

RAW_AGREEMENT = 3.0  # best values within 3x of each other: one constant serves every env
PROBE_AGREEMENT = 2.0  # within 2x in a probe unit: the unit, times the env's fact
RHO_SPREADS = (1.0, 10.0)  # the best rho per reward spread that keeps rho's probe entry
COST_KNOBS = (
    "critics",
    "replay_buffer.batch_size",
    "schedule.critic_gradient_steps",
    "schedule.actor_gradient_steps",
    "loss.num_greedy_samples",
    "loss.num_vae_samples",
    "actor.num_candidates",
)


@dataclass(frozen=True)
class Decision:
    """What the procedure makes of one setting: ``kind`` is constant, probe, cost or env files;
    ``value`` the constant or knob value, or for a probe entry the unit's coefficient (``unit``:
    the setting in the probe's units, ``cbdpi.rule.PROBE_UNITS``), None where the env files keep
    it; ``why`` the numbers it follows from."""

    setting: str
    kind: str
    value: float | int | str | None
    why: str
    unit: str | None = None
    bounds: tuple[float, float] | None = None  # a probe entry's floor and ceiling (the searched range)


@dataclass(frozen=True)
class StudyEvidence:
    """What the procedure reads of one study."""

    env: str
    best: dict  # setting -> the best trial's value
    seed_range: tuple[float, float]  # the best trial's lowest and highest seed
    pareto: list[dict]  # {"gflops", "return", "params"}, cheapest first
    sensitivity: dict  # setting -> [(value, mean, lowest, highest)]
    distributions: dict  # setting -> {"name": ..., "attributes": {...}} (Optuna's JSON)
    facts: dict  # the probe's facts of the env (cbdpi.rule.env_facts)


def _params(overrides: Sequence[str]) -> dict:
    return {k: _number(v) for k, v in (o.split("=", 1) for o in overrides)}


def evidence(report: dict, facts: dict) -> StudyEvidence:
    """A study's report (``cbdpi.study.full_report`` or its export) as the procedure reads it."""
    from cbdpi.errors import ConfigError

    if "best" not in report or not report["best"].get("seeds"):
        raise ConfigError(f"study {report.get('study')!r}: no complete trial with its seeds' values yet")
    if "distributions" not in report:
        raise ConfigError(f"study {report.get('study')!r}: its report lacks the search distributions")
    seeds = list(report["best"]["seeds"].values())
    pareto = sorted(report.get("pareto") or [report["best"]], key=lambda p: p.get("gflops", 0.0))
    return StudyEvidence(
        env=report["study"].removeprefix("cbdpi_"),
        best=_params(report["best"]["overrides"]),
        seed_range=(min(seeds), max(seeds)),
        pareto=[{"gflops": p.get("gflops"), "return": p["return"], "params": _params(p["overrides"])} for p in pareto],
        sensitivity=report.get("sensitivity", {}),
        distributions={k: json.loads(v) if isinstance(v, str) else v for k, v in report["distributions"].items()},
        facts=facts,
    )


def _geometric_mean(values: Sequence[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values))


def _one_digit(value: float) -> float:
    return float(f"{value:.1g}")


def _positive_numbers(values: Sequence) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in values)


def _categorical(distribution: dict) -> bool:
    return distribution["name"] == "CategoricalDistribution"


def _range(distribution: dict) -> tuple[float, float]:
    if _categorical(distribution):
        choices = distribution["attributes"]["choices"]
        return min(choices), max(choices)
    return distribution["attributes"]["low"], distribution["attributes"]["high"]


def _flat_everywhere(setting: str, studies: Sequence[StudyEvidence]) -> list[str] | None:
    """The envs where ``setting`` was swept, if its curve stays within the best trial's seed range
    on each of them over the whole sweep; None where it was swept nowhere or leaves that range."""
    swept = [s for s in studies if s.sensitivity.get(setting)]
    if not swept:
        return None
    for s in swept:
        low, high = s.seed_range
        if any(not low <= mean <= high for _, mean, *_ in s.sensitivity[setting]):
            return None
    return [s.env for s in swept]


def _least_costly_choice(setting: str, studies: Sequence[StudyEvidence]):
    """Of a categorical setting's best choices, the one whose worst loss against each swept env's
    best (in that env's best-trial seed ranges) is smallest: the choice the curves say costs least."""
    choices = [s.best[setting] for s in studies]

    def worst_loss(choice) -> float:
        losses = []
        for s in studies:
            curve = {str(v): mean for v, mean, *_ in s.sensitivity.get(setting, [])}
            if str(choice) in curve:
                width = (s.seed_range[1] - s.seed_range[0]) or 1.0
                best = max(curve.values())
                losses.append((best - curve[str(choice)]) / width)
        return max(losses) if losses else math.inf

    return min(choices, key=worst_loss)


def _constant(setting: str, studies: Sequence[StudyEvidence]) -> Decision | None:
    values = [s.best[setting] for s in studies]
    listed = ", ".join(f"{s.env} {_short(v)}" for s, v in zip(studies, values, strict=True))
    categorical = _categorical(studies[0].distributions[setting])
    if categorical and len({str(v) for v in values}) == 1:
        return Decision(setting, "constant", values[0], f"the same best choice on every env ({listed})")
    if not categorical and _positive_numbers(values) and max(values) / min(values) <= RAW_AGREEMENT:
        value = _one_digit(_geometric_mean(values))
        return Decision(
            setting,
            "constant",
            value,
            f"best values within {max(values) / min(values):.3g}x ({listed}); their geometric mean",
        )
    flat = _flat_everywhere(setting, studies)
    if flat is None:
        return None
    why = f"its sensitivity curves stay within the best trial's seed range ({', '.join(flat)}); best values {listed}"
    if categorical:
        counts = {str(v): sum(str(w) == str(v) for w in values) for v in values}
        shared = [v for v in values if counts[str(v)] > 1]
        value = shared[0] if shared else _least_costly_choice(setting, studies)
        return Decision(setting, "constant", value, why)
    if not _positive_numbers(values):
        return None
    return Decision(setting, "constant", _one_digit(_geometric_mean(values)), why + "; their geometric mean")


def _probe_derived(setting: str, studies: Sequence[StudyEvidence]) -> Decision | None:
    for probe_unit in PROBE_UNITS:
        unit_name, fact = probe_unit.name, probe_unit.fact
        if probe_unit.setting != setting or not all(s.facts.get(fact) for s in studies):
            continue  # an env with no such fact (no time limit, no reward spread) gives no unit
        units = [probe_unit.to_unit(s.best[setting], s.facts[fact]) for s in studies]
        if not _positive_numbers(units) or max(units) / min(units) > PROBE_AGREEMENT:
            continue
        listed = ", ".join(f"{s.env} {u:.3g}" for s, u in zip(studies, units, strict=True))
        return Decision(
            setting,
            "probe",
            float(f"{_geometric_mean(units):.2g}"),
            f"{unit_name} within {max(units) / min(units):.3g}x ({listed}); their geometric mean",
            unit=unit_name,
            bounds=_range(studies[0].distributions[setting]),
        )
    return None


def cheapest_within_seed_range(study: StudyEvidence) -> dict:
    """The Pareto point of least compute whose return lies within the best trial's seed range."""
    low, high = study.seed_range
    # the best trial is on the front and its mean lies within its seeds' range, so one point qualifies
    return next(p for p in study.pareto if low <= p["return"] <= high)


def _cost_knob(setting: str, studies: Sequence[StudyEvidence]) -> Decision:
    picks = [(s, cheapest_within_seed_range(s)) for s in studies]
    values = [p["params"][setting] for _, p in picks]
    listed = ", ".join(
        f"{s.env} {_short(v)} ({p['gflops']:.3g} GFLOPs, return {p['return']:.4g})"
        for (s, p), v in zip(picks, values, strict=True)
    )
    return Decision(
        setting,
        "cost",
        max(values),
        f"the largest of each env's cheapest Pareto point within the best trial's seed range: {listed}",
    )


def _rho_keeps_its_probe_entry(studies: Sequence[StudyEvidence]) -> Decision | None:
    low, high = RHO_SPREADS
    spreads = [(s, s.best["loss.rho"] / s.facts["reward_spread"]) for s in studies if s.facts.get("reward_spread")]
    if any(not low <= r <= high for _, r in spreads):
        return None
    listed = ", ".join(f"{s.env} {r:.3g}" for s, r in spreads) or "no env with a nonzero spread"
    return Decision(
        "loss.rho",
        "probe",
        2.5,
        f"best rho per reward spread within {low:g}-{high:g} ({listed}): 2.5 spreads, at least the paper's 4",
        unit="loss.rho / reward spread",
        bounds=(4.0, math.inf),
    )


def derive_rule(studies: Sequence[StudyEvidence]) -> list[Decision]:
    """Each searched setting's decision, in the order of the settings' names."""
    from cbdpi.errors import ConfigError

    if len(studies) < 2:
        raise ConfigError("the rule needs the studies of at least two envs to compare")
    settings = sorted(set.intersection(*(set(s.best) for s in studies)))
    decisions = []
    for setting in settings:
        decision = None
        if setting == "loss.rho":
            decision = _rho_keeps_its_probe_entry(studies)
        if decision is None and setting in COST_KNOBS:
            decision = _cost_knob(setting, studies)
        if decision is None:
            decision = _constant(setting, studies) or _probe_derived(setting, studies)
        if decision is None:
            listed = ", ".join(f"{s.env} {_short(s.best[setting])}" for s in studies)
            decision = Decision(setting, "env files", None, f"the envs disagree ({listed}); the paper's value")
        decisions.append(decision)
    return decisions


def _short(value) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def rule_markdown(decisions: Sequence[Decision]) -> str:
    """The decisions as a markdown table."""
    lines = ["| setting | the rule takes | value | from |", "|---|---|---|---|"]
    for d in decisions:
        if d.kind == "probe":
            value = f"{_short(d.value)} x the fact ({d.unit})"
        elif d.value is None:
            value = "–"
        else:
            value = _short(d.value)
        lines.append(f"| `{d.setting}` | {d.kind} | {value} | {d.why} |")
    return "\n".join(lines)


def write_rule(decisions: Sequence[Decision], studies: Sequence[str], path: str) -> None:
    """``path`` (``conf/rule.yaml``'s form, read by ``cbdpi.rule.load_rule``): the decisions the
    rule takes (the env files' are left out: their default stays the paper's) and the studies
    they follow from."""
    from omegaconf import OmegaConf

    settings = {}
    for d in decisions:
        if d.kind == "env files":
            continue
        entry = {"kind": d.kind, "value": d.value}
        if d.kind == "probe":
            entry |= {"unit": d.unit, "bounds": list(d.bounds)}
        settings[d.setting] = entry | {"why": d.why}
    header = (
        "# The rule for a new env (cbdpi/rule.py reads it), written by docs/rule.md's procedure:\n"
        f"#   python -m cbdpi.rule_derivation {' '.join(studies)} --write {path}\n"
    )
    body = OmegaConf.to_yaml(OmegaConf.create({"studies": list(studies), "settings": settings}))
    with open(path, "w") as f:
        f.write(header + body)


def study_evidence(paths: Sequence[str]) -> list[StudyEvidence]:
    """The evidence of each study (an export or a sweep directory), with its env's probe."""
    from cbdpi.study import _env_facts, _study_report

    reports = [_study_report(p) for p in paths]
    facts = _env_facts(reports)
    return [evidence(r, facts[r["study"]]) for r in reports]


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from cbdpi.errors import ConfigError

    parser = argparse.ArgumentParser(prog="python -m cbdpi.rule_derivation", description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="+", help="the studies' exports or sweep directories")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="one JSON line instead of the markdown table")
    out.add_argument("--write", metavar="YAML", help="write the rule's file (conf/rule.yaml) from the decisions")
    args = parser.parse_args(argv)
    try:
        decisions = derive_rule(study_evidence(args.studies))
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        return 2
    if args.write:
        write_rule(decisions, args.studies, args.write)
        print(f"cbdpi: wrote {args.write}", file=sys.stderr)
    else:
        print(json.dumps([asdict(d) for d in decisions]) if args.json else rule_markdown(decisions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
