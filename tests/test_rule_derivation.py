"""docs/rule.md's procedure (cbdpi/rule_derivation.py) on studies with known answers, worked by
hand: constants, probe-derived entries, the cost knobs, rho's own clause, what stays the env
files', the written rule read back by cbdpi.rule, and bad input."""

import json
import math

import pytest
from omegaconf import OmegaConf

from cbdpi import rule_derivation
from cbdpi.errors import ConfigError
from cbdpi.rule import RULED, configuration_gaps, derived_settings, load_rule
from cbdpi.rule_derivation import StudyEvidence, derive_rule, write_rule
from conftest import ROOT, compose_config

LOG = {"name": "LogUniformDistribution", "attributes": {"low": 3e-5, "high": 3e-3}}
RHO = {"name": "LogUniformDistribution", "attributes": {"low": 1.0, "high": 100.0}}
WARMUP = {"name": "CategoricalDistribution", "attributes": {"choices": [500, 1000, 2000]}}
GREEDY = {"name": "CategoricalDistribution", "attributes": {"choices": ["min", "q_a"]}}
CRITICS = {"name": "CategoricalDistribution", "attributes": {"choices": [1, 2, 4]}}
BATCH = {"name": "CategoricalDistribution", "attributes": {"choices": [64, 128, 256]}}
DISTRIBUTIONS = {
    "optim.critic_lr": LOG,
    "optim.actor_lr": LOG,
    "optim.vae_lr": LOG,
    "loss.rho": RHO,
    "collector.init_random_frames": WARMUP,
    "loss.greedy_q": GREEDY,
    "critics": CRITICS,
    "replay_buffer.batch_size": BATCH,
}


def study(env, best, seed_range, pareto=(), sensitivity=None, facts=None):
    points = [{"gflops": g, "return": r, "params": {**best, **p}} for g, r, p in pareto]
    points.append({"gflops": 1.0, "return": sum(seed_range) / 2, "params": best})  # the best trial is on the front
    return StudyEvidence(
        env=env,
        best=best,
        seed_range=seed_range,
        pareto=sorted(points, key=lambda p: p["gflops"]),
        sensitivity=sensitivity or {},
        distributions=dict(DISTRIBUTIONS),  # a study's own: a test may add a setting to one
        facts={"reward_spread": 10.0, "episode_length_median": 100.0, "time_limit": 200, **(facts or {})},
    )


def base(**given):
    return {
        "optim.critic_lr": 1e-3,
        "optim.actor_lr": 1e-4,
        "optim.vae_lr": 1e-3,
        "loss.rho": 25.0,
        "collector.init_random_frames": 1000,
        "loss.greedy_q": "min",
        "critics": 4,
        "replay_buffer.batch_size": 128,
        **given,
    }


def decisions(*studies):
    return {d.setting: d for d in derive_rule(studies)}


def test_values_within_3x_make_a_constant_the_geometric_mean_to_one_digit():
    made = decisions(
        study("A", base(**{"optim.critic_lr": 1e-3}), (0, 10)),
        study("B", base(**{"optim.critic_lr": 2e-3}), (0, 10)),
        study("C", base(**{"optim.critic_lr": 2.5e-3}), (0, 10)),
    )
    critic_lr = made["optim.critic_lr"]
    # (1e-3 x 2e-3 x 2.5e-3)^(1/3) = 1.71e-3, to one digit 2e-3
    assert (critic_lr.kind, critic_lr.value) == ("constant", 0.002)
    assert "within 2.5x" in critic_lr.why


def test_values_more_than_3x_apart_stay_the_env_files_unless_their_curves_are_flat():
    far = [base(**{"optim.actor_lr": 3e-5}), base(**{"optim.actor_lr": 3e-3})]  # 100x apart
    made = decisions(study("A", far[0], (0, 10)), study("B", far[1], (0, 10)))
    assert (made["optim.actor_lr"].kind, made["optim.actor_lr"].value) == ("env files", None)
    # swept on A only, every value's mean within A's best seeds (0..10): flat, so one constant serves
    flat = {"optim.actor_lr": [[1e-5, 2.0, 0.0, 4.0], [3e-5, 5.0, 0.0, 10.0], [1e-4, 9.9, 8.0, 12.0]]}
    made = decisions(study("A", far[0], (0, 10), sensitivity=flat), study("B", far[1], (0, 10)))
    assert (made["optim.actor_lr"].kind, made["optim.actor_lr"].value) == ("constant", 0.0003)  # sqrt(3e-5 x 3e-3)
    # one value's mean below the seed range: the curve is not flat
    steep = {"optim.actor_lr": [[1e-5, -1.0, -3.0, 1.0], [3e-5, 5.0, 0.0, 10.0]]}
    made = decisions(study("A", far[0], (0, 10), sensitivity=steep), study("B", far[1], (0, 10)))
    assert made["optim.actor_lr"].kind == "env files"


def test_a_categorical_setting_is_a_constant_where_every_env_picks_the_same_choice():
    same = decisions(study("A", base(), (0, 10)), study("B", base(), (0, 10)))
    assert (same["loss.greedy_q"].kind, same["loss.greedy_q"].value) == ("constant", "min")
    apart = decisions(study("A", base(), (0, 10)), study("B", base(**{"loss.greedy_q": "q_a"}), (0, 10)))
    assert apart["loss.greedy_q"].kind == "env files"


def test_values_that_agree_within_2x_in_a_probe_unit_are_derived_from_the_probe_and_read_back(tmp_path):
    # warm-ups 500 and 2000 (4x apart) over median random episodes of 50 and 250: 10 and 8 episodes
    made = decisions(
        study("A", base(**{"collector.init_random_frames": 500}), (0, 10), facts={"episode_length_median": 50.0}),
        study("B", base(**{"collector.init_random_frames": 2000}), (0, 10), facts={"episode_length_median": 250.0}),
    )
    warmup = made["collector.init_random_frames"]
    assert (warmup.kind, warmup.unit, warmup.bounds) == ("probe", "warm-up / median random episode", (500, 2000))
    assert warmup.value == pytest.approx(8.9)  # sqrt(10 x 8) = 8.94, to 2 digits
    path = tmp_path / "rule.yaml"
    write_rule(list(made.values()), ["A", "B"], str(path))
    read = {d.setting: d for d in load_rule(path)}
    derive = read["collector.init_random_frames"].value
    assert derive({"episode_length_median": 120.0}) == 1100  # 8.9 x 120 = 1068, to 2 digits; an int
    assert derive({"episode_length_median": 1000.0}) == 2000  # held at the searched range's top
    assert derive({"episode_length_median": 6.0}) == 500  # and at its bottom
    assert read["optim.critic_lr"].value({}) == 0.001  # a constant reads no fact
    assert (made["optim.actor_lr"].kind, read["optim.actor_lr"].value({})) == ("constant", 0.0001)  # both envs' 1e-4
    assert OmegaConf.load(path).studies == ["A", "B"]


def test_the_cost_knobs_take_each_envs_cheapest_point_within_the_best_seeds_and_the_largest_of_those():
    a = study(
        "A",
        base(critics=4, **{"replay_buffer.batch_size": 256}),
        (-600.0, -400.0),
        # 0.2 GFLOPs scores -700, outside -600..-400; 0.5 scores -550, inside: A's cheapest enough point
        pareto=[(0.2, -700.0, {"critics": 1, "replay_buffer.batch_size": 64}), (0.5, -550.0, {"critics": 2})],
    )
    b = study(
        "B", base(critics=4, **{"replay_buffer.batch_size": 64}), (100.0, 300.0), pareto=[(0.3, 150.0, {"critics": 1})]
    )
    made = decisions(a, b)
    assert (made["critics"].kind, made["critics"].value) == ("cost", 2)  # A's 2, B's 1
    assert made["replay_buffer.batch_size"].value == 256  # A's point keeps its best trial's 256, B's 64
    assert "A 2 (0.5 GFLOPs, return -550)" in made["critics"].why


def test_rho_keeps_its_probe_entry_while_the_best_rho_lies_within_1_to_10_reward_spreads():
    # spreads of 10: rho 25 is 2.5 spreads on A and 60 is 6 on B; an env with no spread does not count
    made = decisions(
        study("A", base(), (0, 10)),
        study("B", base(**{"loss.rho": 60.0}), (0, 10)),
        study("C", base(**{"loss.rho": 4.5}), (0, 10), facts={"reward_spread": 0.0}),
    )
    rho = made["loss.rho"]
    assert (rho.kind, rho.value, rho.unit, rho.bounds) == ("probe", 2.5, "loss.rho / reward spread", (4.0, math.inf))
    # rho 2 over a spread of 10 is 0.2 spreads: the clause ends, and the general steps decide
    made = decisions(study("A", base(**{"loss.rho": 2.0}), (0, 10)), study("B", base(**{"loss.rho": 60.0}), (0, 10)))
    assert made["loss.rho"].kind == "env files"  # 30x apart, and 0.2 vs 6 spreads: 30x in the unit too


def test_the_committed_rule_file_is_what_the_rule_reads_and_config_yaml_defers_to_it():
    committed = OmegaConf.load(ROOT / "conf" / "rule.yaml")
    assert set(RULED) == set(committed.settings)
    assert configuration_gaps() == []  # config.yaml defers to each setting of the rule, paper.yaml gives each
    config = OmegaConf.load(ROOT / "conf" / "config.yaml")
    assert OmegaConf.to_container(config.loss)["rho"] == "${rule:loss.rho}"
    # the paper's settings give every setting the rule gives: the rule takes none of them
    paper = compose_config(["env=Pendulum-v1", "+experiment=paper"])
    assert not [s for s, d in derived_settings(paper).items() if d["in_use"]]


def test_a_rule_config_yaml_does_not_defer_to_is_named_as_work_left(tmp_path):
    made = decisions(study("A", base(), (0, 10)), study("B", base(), (0, 10)))
    path = tmp_path / "rule.yaml"
    write_rule(list(made.values()), ["A", "B"], str(path))
    conf = tmp_path / "conf"  # a configuration that defers rho only; the paper's settings give rho
    (conf / "experiment").mkdir(parents=True)
    (conf / "config.yaml").write_text("optim: {critic_lr: 1.0e-4}\nloss: {rho: '${rule:loss.rho}'}\n")
    (conf / "experiment" / "paper.yaml").write_text("loss: {rho: 4.0}\n")
    gaps = configuration_gaps(path, conf)
    assert "conf/config.yaml: optim.critic_lr is not ${rule:optim.critic_lr}" in gaps
    assert "conf/experiment/paper.yaml: loss.greedy_q not given (the paper's value)" in gaps
    assert not any(g.startswith("conf/config.yaml: loss.rho") for g in gaps)  # config.yaml defers rho already
    rho_gone = [d for d in made.values() if d.setting != "loss.rho"]
    write_rule(rho_gone, ["A", "B"], str(path))  # rho left to the env files: config.yaml's ${rule:loss.rho} dangles
    assert "conf/config.yaml: ${rule:loss.rho}, which conf/rule.yaml does not give" in configuration_gaps(path, conf)


def test_the_command_answers_one_study_or_a_study_without_seeds_in_one_line(tmp_path, capsys):
    export = ROOT / "docs" / "runs" / "studies" / "cbdpi_Pendulum-v1"
    assert rule_derivation.main([str(export)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line == "cbdpi: error: the rule needs the studies of at least two envs to compare"
    unfinished = tmp_path / "cbdpi_Pendulum-v1"
    unfinished.mkdir()
    (unfinished / "study.json").write_text(json.dumps({"study": "cbdpi_Pendulum-v1", "complete": 0}))
    assert rule_derivation.main([str(export), str(unfinished)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "no complete trial with its seeds' values yet" in line


def test_the_command_on_the_exported_studies_prints_one_decision_per_searched_setting(capsys):
    exports = sorted((ROOT / "docs" / "runs" / "studies").glob("cbdpi_*"))
    assert rule_derivation.main([str(p) for p in exports[:2]]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0] == "| setting | the rule takes | value | from |"
    assert len(table) == 2 + 16  # the 16 searched settings
    assert rule_derivation.main([*map(str, exports[:2]), "--json"]) == 0
    made = {d["setting"]: d for d in json.loads(capsys.readouterr().out)}
    assert made["critics"]["kind"] == "cost" and made["critics"]["value"] in (1, 2, 4)


def test_numeric_choices_within_3x_are_no_constant_but_can_agree_in_the_probes_unit():
    # warm-ups 1000 and 2000 are 2x apart, but a categorical setting is a constant only where the
    # choice is the same; over median episodes of 100 and 200 both are 10 episodes: a probe entry
    made = decisions(
        study("A", base(**{"collector.init_random_frames": 1000}), (0, 10), facts={"episode_length_median": 100.0}),
        study("B", base(**{"collector.init_random_frames": 2000}), (0, 10), facts={"episode_length_median": 200.0}),
    )
    assert (made["collector.init_random_frames"].kind, made["collector.init_random_frames"].value) == ("probe", 10.0)


def test_gamma_agrees_as_a_horizon_per_time_limit_and_is_derived_back_from_it(tmp_path):
    gammas = {"name": "CategoricalDistribution", "attributes": {"choices": [0.95, 0.98, 0.99]}}
    a = study("A", base(**{"loss.gamma": 0.95}), (0, 10), facts={"time_limit": 200})
    b = study("B", base(**{"loss.gamma": 0.99}), (0, 10), facts={"time_limit": 1000})
    for s in (a, b):
        s.distributions["loss.gamma"] = gammas
    gamma = decisions(a, b)["loss.gamma"]
    # horizons of 20 and 100 steps: a tenth of each time limit
    assert (gamma.kind, gamma.value, gamma.bounds) == ("probe", 0.1, (0.95, 0.99))
    path = tmp_path / "rule.yaml"
    write_rule([gamma], ["A", "B"], str(path))
    derive = load_rule(path)[0].value
    assert derive({"time_limit": 500}) == pytest.approx(0.98)  # a horizon of 50 steps
    assert derive({"time_limit": 330}) == pytest.approx(1 - 1 / 33)  # 33 steps, not gamma rounded to 0.97
    assert derive({"time_limit": 10_000}) == 0.99  # held within the searched range
    with pytest.raises(ConfigError, match="derives loss.gamma from the probe's time_limit, which is None"):
        derive({"env": "NoLimit-v0", "time_limit": None})


def test_a_sweep_that_has_not_finished_is_no_flat_curve():
    far = [base(**{"optim.actor_lr": 3e-5}), base(**{"optim.actor_lr": 3e-3})]
    # only the best trial's own point and one other: the sweep's other values have not finished
    partial = {"optim.actor_lr": [[1e-5, 5.0, 0.0, 10.0], [3e-5, 5.0, 0.0, 10.0]]}
    made = decisions(study("A", far[0], (0, 10), sensitivity=partial), study("B", far[1], (0, 10)))
    assert made["optim.actor_lr"].kind == "env files"


def test_a_flat_categorical_setting_takes_the_choice_most_envs_share_else_the_one_that_costs_least():
    flat = {"loss.greedy_q": [["min", 5.0, 0.0, 10.0], ["q_a", 4.0, 1.0, 8.0]]}  # within 0..10: flat
    min_, q_a = base(), base(**{"loss.greedy_q": "q_a"})
    made = decisions(study("A", min_, (0, 10), sensitivity=flat), study("B", q_a, (0, 10)), study("C", q_a, (0, 10)))
    assert (made["loss.greedy_q"].kind, made["loss.greedy_q"].value) == ("constant", "q_a")  # two of three
    made = decisions(study("A", min_, (0, 10), sensitivity=flat), study("B", q_a, (0, 10)))
    # one each: on A's curve min loses nothing and q_a 1 of 5's best, in A's seed range of 10
    assert made["loss.greedy_q"].value == "min"


def test_rho_that_leaves_its_clause_can_still_agree_in_spreads_and_keeps_the_papers_floor(tmp_path):
    # rho 0.5 and 0.8 spreads (outside 1-10) on A and B; C has no spread and is left out of the unit
    made = decisions(
        study("A", base(**{"loss.rho": 5.0}), (0, 10)),
        study("B", base(**{"loss.rho": 16.0}), (0, 10), facts={"reward_spread": 20.0}),
        study("C", base(**{"loss.rho": 60.0}), (0, 10), facts={"reward_spread": 0.0}),
    )
    rho = made["loss.rho"]
    assert (rho.kind, rho.value, rho.bounds) == ("probe", 0.63, (4.0, math.inf))  # sqrt(0.5 x 0.8)
    path = tmp_path / "rule.yaml"
    write_rule([rho], ["A", "B", "C"], str(path))
    derive = load_rule(path)[0].value
    assert derive({"reward_spread": 100.0}) == 63.0 and derive({"reward_spread": 0.0}) == 4.0


def test_a_study_without_a_pareto_front_cannot_set_the_cost_knobs(capsys):
    single = study("A", base(), (0, 10))
    single.pareto[:] = [{"gflops": None, "return": 5.0, "params": base()}]
    with pytest.raises(ConfigError, match="the cost knobs need its Pareto front"):
        derive_rule([single, study("B", base(), (0, 10))])
