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
from cbdpi.study import _number, _short, positive_numbers

RAW_AGREEMENT = 3.0  # best values within 3x of each other: one constant serves every env
PROBE_AGREEMENT = 2.0  # within 2x in a probe unit: the unit, times the env's fact
RHO_SPREADS = (1.0, 10.0)  # the best rho per reward spread that keeps rho's probe entry
RHO_BOUNDS = (4.0, math.inf)  # a derived rho: at least the paper's 4 (4.2), no ceiling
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
    integer: bool = False  # a probe entry of an integer setting (the warm-up): its values rounded to integers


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
    pareto = sorted(report.get("pareto") or [report["best"]], key=lambda p: p.get("gflops") or 0.0)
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


def _one_digit(value: float, integer: bool) -> float | int:
    rounded = float(f"{value:.1g}")
    return int(rounded) if integer else rounded


def _integers(values: Sequence) -> bool:
    return all(isinstance(v, int) and not isinstance(v, bool) for v in values)


def _categorical(distribution: dict) -> bool:
    return distribution["name"] == "CategoricalDistribution"


def _range(distribution: dict) -> tuple[float, float]:
    if _categorical(distribution):
        choices = distribution["attributes"]["choices"]
        return min(choices), max(choices)
    return distribution["attributes"]["low"], distribution["attributes"]["high"]


def _same(a, b) -> bool:
    """Whether two values of a setting are the same choice, however each was read (an override's
    text, a config's number, JSON)."""
    return _number(str(a)) == _number(str(b))


def _flat_everywhere(setting: str, studies: Sequence[StudyEvidence]) -> list[str] | None:
    """The envs where ``setting`` was swept, if its curve stays within the best trial's seed range
    on each of them over the whole sweep; None where it was swept nowhere or leaves that range.
    A curve counts as a sweep with at least two values besides the best trial's own (one for a
    setting with two choices): ``cbdpi.study.sensitivity_curves`` always holds that point, and a
    sweep some of whose values have not finished shows only those that have."""
    swept = []
    for s in studies:
        curve = s.sensitivity.get(setting) or []
        others = [p for p in curve if not _same(p[0], s.best[setting])]
        distribution = s.distributions[setting]
        needed = min(2, len(distribution["attributes"]["choices"]) - 1) if _categorical(distribution) else 2
        if len(others) >= needed:
            swept.append(s)
    if not swept:
        return None
    for s in swept:
        low, high = s.seed_range
        if any(not low <= mean <= high for _, mean, *_ in s.sensitivity[setting]):
            return None
    return [s.env for s in swept]


def _least_costly_choice(setting: str, candidates: Sequence, studies: Sequence[StudyEvidence]):
    """Of ``candidates`` (a categorical setting's best choices), the one whose largest loss on a
    swept env's curve (against the curve's best mean, in that env's best-trial seed ranges) is
    smallest; a choice missing from a swept env's curve counts as the largest loss there. Ties go
    to the first in the search space's order of choices."""
    order = studies[0].distributions[setting]["attributes"]["choices"]

    def worst_loss(choice) -> float:
        losses = []
        for s in studies:
            curve = s.sensitivity.get(setting) or []
            if not curve:
                continue
            width = (s.seed_range[1] - s.seed_range[0]) or 1.0
            best = max(mean for _, mean, *_ in curve)
            means = [mean for v, mean, *_ in curve if _same(v, choice)]
            losses.append((best - means[0]) / width if means else math.inf)
        return max(losses) if losses else math.inf

    rank = {str(c): i for i, c in enumerate(order)}
    return min(candidates, key=lambda c: (worst_loss(c), rank.get(str(c), len(order))))


def _constant(setting: str, studies: Sequence[StudyEvidence]) -> Decision | None:
    values = [s.best[setting] for s in studies]
    listed = ", ".join(f"{s.env} {_short(str(v))}" for s, v in zip(studies, values, strict=True))
    categorical = _categorical(studies[0].distributions[setting])
    if categorical and all(_same(v, values[0]) for v in values):
        return Decision(setting, "constant", values[0], f"the same best choice on every env ({listed})")
    if not categorical and positive_numbers(values) and max(values) / min(values) <= RAW_AGREEMENT:
        value = _one_digit(_geometric_mean(values), _integers(values))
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
    if categorical:  # the choice most envs share; among equally shared ones, the one the curves say costs least
        counts = [sum(_same(w, v) for w in values) for v in values]
        tied = [v for v, c in zip(values, counts, strict=True) if c == max(counts)]
        value = tied[0] if len({str(v) for v in tied}) == 1 else _least_costly_choice(setting, tied, studies)
        return Decision(setting, "constant", value, why)
    if not positive_numbers(values):
        return None
    value = _one_digit(_geometric_mean(values), _integers(values))
    return Decision(setting, "constant", value, why + "; their geometric mean")


def _probe_derived(setting: str, studies: Sequence[StudyEvidence]) -> Decision | None:
    """Step 2. The envs whose fact is 0 or unknown (InvertedPendulum-v5's reward spread, an env
    without a time limit) have no value in the unit and are left out of the comparison, if two
    envs remain; rho's bounds are its clause's (at least the paper's 4), every other setting's the
    searched range."""
    for probe_unit in PROBE_UNITS:
        if probe_unit.setting != setting:
            continue
        measured = [s for s in studies if s.facts.get(probe_unit.fact)]
        if len(measured) < 2:
            continue
        units = [probe_unit.to_unit(s.best[setting], s.facts[probe_unit.fact]) for s in measured]
        if not positive_numbers(units) or max(units) / min(units) > PROBE_AGREEMENT:
            continue
        listed = ", ".join(f"{s.env} {u:.3g}" for s, u in zip(measured, units, strict=True))
        bounds = RHO_BOUNDS if setting == "loss.rho" else _range(studies[0].distributions[setting])
        return Decision(
            setting,
            "probe",
            float(f"{_geometric_mean(units):.2g}"),
            f"{probe_unit.name} within {max(units) / min(units):.3g}x ({listed}); their geometric mean",
            unit=probe_unit.name,
            bounds=bounds,
            integer=_integers([s.best[setting] for s in studies]),
        )
    return None


def cheapest_within_seed_range(study: StudyEvidence) -> dict:
    """The Pareto point of least compute whose return lies within the best trial's seed range."""
    from cbdpi.errors import ConfigError

    low, high = study.seed_range
    # the best trial is on the front and its mean lies within its seeds' range, so one point qualifies
    point = next((p for p in study.pareto if low <= p["return"] <= high), None)
    if point is None or point["gflops"] is None:
        raise ConfigError(
            f"study of {study.env}: the cost knobs need its Pareto front of return against GFLOPs "
            "(a two-objective study, conf/search/cbdpi.yaml)"
        )
    return point


def _cost_knob(setting: str, studies: Sequence[StudyEvidence]) -> Decision:
    picks = [(s, cheapest_within_seed_range(s)) for s in studies]
    values = [p["params"][setting] for _, p in picks]
    listed = ", ".join(
        f"{s.env} {_short(str(v))} ({p['gflops']:.3g} GFLOPs, return {p['return']:.4g})"
        for (s, p), v in zip(picks, values, strict=True)
    )
    return Decision(
        setting,
        "cost",
        max(values),
        f"the largest of each env's cheapest Pareto point within the best trial's seed range: {listed}",
    )


def _rho_keeps_its_probe_entry(studies: Sequence[StudyEvidence]) -> Decision | None:
    """rho's clause, on every study (the text names the two studies after Pendulum-v1's: its own
    best rho is 9.2 spreads, so it cannot change the outcome)."""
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
        bounds=RHO_BOUNDS,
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
            listed = ", ".join(f"{s.env} {_short(str(s.best[setting]))}" for s in studies)
            decision = Decision(setting, "env files", None, f"the envs disagree ({listed}); conf/config.yaml's default")
        decisions.append(decision)
    return decisions


def rule_markdown(decisions: Sequence[Decision]) -> str:
    """The decisions as a markdown table."""
    lines = ["| setting | the rule takes | value | from |", "|---|---|---|---|"]
    for d in decisions:
        if d.kind == "probe":
            value = f"{_short(str(d.value))} x the fact ({d.unit})"
        elif d.value is None:
            value = "–"
        else:
            value = _short(str(d.value))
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
            entry |= {"unit": d.unit, "bounds": list(d.bounds), "integer": d.integer}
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
        from pathlib import Path

        from cbdpi.rule import configuration_gaps

        write_rule(decisions, args.studies, args.write)
        print(f"cbdpi: wrote {args.write}", file=sys.stderr)
        for gap in configuration_gaps(Path(args.write)):  # what to edit by hand for the rule to take effect
            print(f"cbdpi: to do: {gap}", file=sys.stderr)
    else:
        print(json.dumps([asdict(d) for d in decisions]) if args.json else rule_markdown(decisions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
