"""The peers CBDPI is compared with (cbdpi/baselines/): TQC, TD3, CrossQ, and SAC with the paper's
and the zoo's settings. Each builds from real env specs, steps what its schedule says it steps (and
nothing else), resumes exactly, and learns Pendulum in a short run of the real pipeline."""

import json
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.baselines.config import BASELINE_SECTIONS
from cbdpi.baselines.crossq import ReferenceModeCrossQLoss
from cbdpi.baselines.networks import BatchRenorm
from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater
from cbdpi.checkpoint import read_state
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.run import train
from conftest import compose_config

NEW = ["tqc", "td3", "crossq", "sac_zoo"]
# every network small: the tests check what each update touches, not how well it learns
SMALL = {
    "tqc": ["tqc.hidden=[32,32]", "tqc.num_quantiles=5", "tqc.drop_per_net=1"],
    "td3": ["td3.hidden=[32,32]"],
    "crossq": ["crossq.actor_hidden=[32,32]", "crossq.critic_hidden=[32,32]", "crossq.renorm_warmup=4"],
    "sac_zoo": ["sac.hidden=[32,32]"],
    "sac": ["sac.hidden=[32,32]"],
}


def _cfg(algo, env="Pendulum-v1", extra=()):
    return compose_config(
        [f"env={env}", f"algo={algo}", "compile=false", "replay_buffer.batch_size=32", *SMALL[algo], *extra]
    )


def _build(algo, env="Pendulum-v1", extra=()):
    cfg = _cfg(algo, env, extra)
    torch.manual_seed(0)
    train_env = make_env(cfg.env, 0)
    actor, loss = make_actor_and_loss(cfg, train_env)
    updater = make_updater(cfg, loss)
    buffer = make_replay_buffer(cfg)
    buffer.extend(train_env.rollout(100, break_when_any_done=False))
    return cfg, train_env, actor, loss, updater, buffer


@pytest.mark.parametrize("env", ["Pendulum-v1", "BipedalWalker-v3"])
@pytest.mark.parametrize("algo", NEW)
def test_builds_from_the_env_specs_and_acts_in_the_box(algo, env):
    cfg, train_env, actor, loss, updater, buffer = _build(algo, env)
    space = train_env.action_spec.space
    obs = train_env.reset()
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with torch.no_grad(), set_exploration_type(mode):
            action = actor(obs.clone())["action"]
        assert action.shape == space.low.shape
        assert (action >= space.low).all() and (action <= space.high).all()
    metrics = updater.update(updater.sample(buffer))
    assert all(torch.isfinite(v).all() for v in metrics.values())
    assert "loss_qvalue" in metrics.keys()


def _snapshot(loss):
    """The loss's state, less the action box's bounds (constant buffers of the tanh layers)."""
    return {
        k: v.detach().clone() for k, v in loss.state_dict().items() if not k.endswith(("action_low", "action_high"))
    }


def _changed(before, after):
    return {k for k in before if not torch.equal(before[k], after[k])}


def _group(keys, prefix):
    return {k for k in keys if k.startswith(prefix)}


@pytest.mark.parametrize("algo", ["sac", "sac_zoo", "tqc"])
def test_sac_family_steps_critics_actor_and_alpha_and_polyak_steps_the_targets_every_update(algo):
    cfg, _, actor, loss, updater, buffer = _build(algo)
    tau = cfg[BASELINE_SECTIONS[algo]].tau
    assert (loss.target_qvalue_network_params.detach() == loss.qvalue_network_params.detach()).all()  # copies at first
    for update in range(2):
        batch = updater.sample(buffer)
        assert batch.shape == (cfg.replay_buffer.batch_size,)
        online_before = loss.qvalue_network_params.detach().clone()
        target_before = loss.target_qvalue_network_params.detach().clone()
        actor_before = {k: v.detach().clone() for k, v in actor.named_parameters()}
        assert actor_before
        loss_actor_before = loss.actor_network_params.detach().clone()
        alpha_before = loss.log_alpha.exp().item()

        metrics = updater.update(batch)

        assert set(metrics.keys()) == {"loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"}
        assert all(v.shape == () and torch.isfinite(v) for v in metrics.values())
        assert updater.num_updates == update + 1
        online_after = loss.qvalue_network_params.detach()
        target_after = loss.target_qvalue_network_params.detach()
        for key, value in online_after.items(True, True):
            assert not torch.equal(value, online_before[key]), key
            expected = (1 - tau) * target_before[key] + tau * value  # the Polyak step, after the critic's
            torch.testing.assert_close(target_after[key], expected, rtol=1e-6, atol=1e-8)
            assert not torch.equal(target_after[key], target_before[key]), key
        for key, value in loss.actor_network_params.detach().items(True, True):
            assert not torch.equal(value, loss_actor_before[key]), key
        # the acting policy shares its parameters with the loss
        for name, param in actor.named_parameters():
            assert not torch.equal(param, actor_before[name]), name
        assert loss.log_alpha.exp().item() != alpha_before
        assert metrics["alpha"].item() == pytest.approx(alpha_before)  # the coefficient the losses used


def test_td3_steps_the_critics_every_update_and_actor_and_targets_every_policy_delay():
    cfg, _, _, loss, updater, buffer = _build("td3")
    assert cfg.td3.policy_delay == 2
    keys = set(_snapshot(loss))
    critic, actor = _group(keys, "qvalue_network_params"), _group(keys, "actor_network_params")
    targets = _group(keys, "target_")
    assert targets and critic and actor
    for update in range(4):
        before = _snapshot(loss)
        updater.update(updater.sample(buffer))
        changed = _changed(before, _snapshot(loss))
        if update % 2 == 0:  # updates 1 and 3 of TD3's delayed schedule: everything
            assert changed == critic | actor | targets, update
        else:
            assert changed == critic, update


def test_td3_explores_with_gaussian_noise_in_half_widths_of_the_box():
    cfg, train_env, actor, *_ = _build("td3")
    obs = train_env.reset().expand(4000).clone()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        mean = actor(obs.clone())["action"]
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        noisy = actor(obs.clone())["action"]
    noise = noisy - mean
    half = float(train_env.action_spec.space.high[0])  # Pendulum: [-2, 2]
    assert mean.abs().max() < 1.0  # far from the box's edges, so no clipping bends the noise
    assert noise.mean().abs() < 0.02
    assert noise.std().item() == pytest.approx(cfg.td3.exploration_noise * half, rel=0.05)


def test_crossq_steps_the_critics_every_update_and_the_actor_every_policy_delay():
    cfg, _, actor, loss, updater, buffer = _build("crossq", extra=["crossq.policy_delay=3"])
    keys = set(_snapshot(loss))
    assert not _group(keys, "target_")  # CrossQ has no target networks
    critic, policy = _group(keys, "qvalue_network_params"), _group(keys, "actor_network_params")
    for update in range(4):
        before = _snapshot(loss)
        updater.update(updater.sample(buffer))
        changed = _changed(before, _snapshot(loss))
        assert critic <= changed, update
        if update % 3 == 0:
            assert policy <= changed and "log_alpha" in changed, update
        else:
            assert not (changed & policy) and "log_alpha" not in changed, update
    # acting and evaluation see the running statistics
    assert not actor.training and not loss.qvalue_network.training


def test_crossq_draws_the_next_action_from_the_actor_in_eval_mode():
    """sbx computes a' with the actor's running statistics; TorchRL's CrossQLoss alone would draw
    it in train mode, moving the actor's statistics with every critic step."""
    _, _, actor, loss, updater, buffer = _build("crossq", extra=["crossq.policy_delay=1000"])
    assert isinstance(loss, ReferenceModeCrossQLoss)
    updater.update(updater.sample(buffer))  # update 1: critic and actor
    stats = {k: v.clone() for k, v in loss.actor_network_params.items(True, True) if "running" in str(k)}
    assert stats
    for _ in range(3):  # critic steps only
        updater.update(updater.sample(buffer))
    for key, value in stats.items():
        assert torch.equal(loss.actor_network_params[key], value), key


def test_batch_renorm_warmup_counter_stops_and_the_corrections_stay_capped():
    torch.manual_seed(0)
    layer = BatchRenorm(3, momentum=0.5, warmup_steps=2, max_r=3.0, max_d=5.0)
    for _ in range(7):  # 3.5 warm-ups: the library's factor would be 3 by now
        layer(torch.randn(64, 3))
    assert int(layer.num_batches_tracked) == 2
    x = torch.randn(64, 3) * 10 + 4  # far from the running statistics: r and d clip
    running_mean, running_std = layer.running_mean.clone(), (layer.running_var + layer.eps).sqrt()
    out = layer(x)
    b_mean, b_std = x.mean(0), (x.var(0, unbiased=False) + layer.eps).sqrt()
    r = (b_std / running_std).clamp(1 / 3.0, 3.0)
    d = ((b_mean - running_mean) / running_std).clamp(-5.0, 5.0)
    torch.testing.assert_close(out, (x - b_mean) / b_std * r + d)  # weight 1, bias 0
    layer.eval()
    assert layer(torch.zeros(3)).shape == (3,)  # one env's observation, as a collector acts


def _resume_cfg(algo, run_dir, frames):
    return compose_config(
        [
            "env=Pendulum-v1",
            f"algo={algo}",
            "compile=false",
            "threads=1",
            "replay_buffer.batch_size=32",
            *SMALL[algo],
            "collector.init_random_frames=100",
            f"collector.total_frames={frames}",
            "eval.interval=100",
            "eval.episodes=1",
            "checkpoint.interval=150",
            "logger.log_interval=50",
            f"hydra.run.dir={run_dir}",
        ]
    )


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["tqc", "td3", "crossq"])
def test_checkpoint_and_resume_continue_exactly_as_a_straight_run(tmp_path, algo):
    from cbdpi.resume import resume_config

    straight, stopped = tmp_path / "straight", tmp_path / "stopped"
    whole = train(_resume_cfg(algo, straight, 300), str(straight))
    train(_resume_cfg(algo, stopped, 150), str(stopped))  # stops at its checkpoint at frame 150
    cfg = _resume_cfg(algo, stopped, 300)
    cfg.resume = str(stopped)
    resumed = train(resume_config(cfg, str(stopped), ["collector.total_frames=300"]), str(stopped), resume=True)
    # evaluations at 100, 200, 300 (and 150, the stopped run's last frame) play the same policies
    straight_evals = dict(map(tuple, whole["eval_returns"]))
    resumed_evals = dict(map(tuple, resumed["eval_returns"]))
    assert {k: v for k, v in resumed_evals.items() if k != 150} == straight_evals
    a = read_state(Path(latest_checkpoint(str(straight))) / "state.pt")
    b = read_state(Path(latest_checkpoint(str(stopped))) / "state.pt")
    assert a["frames"] == b["frames"] == 300
    for key in a["loss"]:
        assert torch.equal(a["loss"][key], b["loss"][key]), key
    assert a["updater"]["num_updates"] == b["updater"]["num_updates"] > 0
    assert json.loads((stopped / "summary.json").read_text())["frames"] == 300


# One short run of the real pipeline per algorithm (train(): collector, buffer, evaluation),
# (overrides, frames, threshold). Untrained policies score -1400 to -1700 on these start states;
# TQC and CrossQ pass -700 by 3000 frames, TD3 learns slower with these small networks (seed 0:
# -1205 at 3000 frames, -899 at 5000, -600 at 6000), hence its longer run and lower bar; the
# paper's SAC with CPU-sized networks scored -749 at 3000 frames (seed 0), so TD3's bar, 300 above
# the best untrained score.
LEARNS = {
    "tqc": (["tqc.hidden=[64,64]", "tqc.lr=1e-3"], 3000, -700.0),
    "td3": (["td3.hidden=[64,64]"], 5000, -1100.0),
    "crossq": (["crossq.actor_hidden=[64,64]", "crossq.critic_hidden=[128,128]"], 3000, -700.0),
    "sac": (["sac.hidden=[64,64]", "sac.lr=1e-3"], 3000, -1100.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(LEARNS))
def test_learns_pendulum_in_a_short_run(tmp_path, algo):
    extra, frames, threshold = LEARNS[algo]
    cfg = compose_config(
        [
            "env=Pendulum-v1",
            f"algo={algo}",
            "compile=false",
            "threads=1",
            "replay_buffer.batch_size=128",
            *extra,
            "collector.init_random_frames=500",
            f"collector.total_frames={frames}",
            f"eval.interval={frames}",
            "eval.episodes=5",
            "logger.backend=none",
            "checkpoint.interval=0",
        ]
    )
    summary = train(cfg, str(tmp_path))
    assert summary["last_eval_return"] > threshold, summary["eval_returns"]


@pytest.mark.parametrize("algo", ["tqc", "sac_zoo", "td3", "crossq"])
def test_another_envs_tuned_settings_are_refused_and_the_algorithms_defaults_one_override_away(algo):
    from cbdpi.config import validate_config
    from cbdpi.errors import ConfigError

    section = BASELINE_SECTIONS[algo]
    # env.name= over the default env file would have trained with BipedalWalker-v3's tuned values
    with pytest.raises(ConfigError) as refused:
        validate_config(compose_config(["env.name=Pendulum-v1", f"algo={algo}"]))
    assert str(refused.value) == (
        f"env.name=Pendulum-v1: algo={algo} has the zoo's settings for BipedalWalker-v3 "
        f"(conf/algo_env/{algo}_BipedalWalker-v3.yaml, picked by the env file); pick the env by its file "
        f"(env=..., conf/env/) or train with {algo}'s defaults (~algo_env)"
    )
    plain = compose_config(["env.name=Pendulum-v1", f"algo={algo}", "~algo_env"])
    validate_config(plain)
    assert plain[section].tuned_for is None and plain[section].gamma == 0.99  # the library's default
    tuned = compose_config(["env=Pendulum-v1", f"algo={algo}"])
    validate_config(tuned)
    assert tuned[section].tuned_for == "Pendulum-v1"
