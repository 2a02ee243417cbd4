"""cbdpi.cost: FLOPs counted by hand on a matrix product, the same count as torch's own
FlopCounterMode on CBDPI's update, and counts that follow the settings they depend on."""

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from cbdpi.cost import MatmulFlops, env_step_flops
from conftest import compose_config

# small, so that the counting (a Python hook on every operator) takes a second: the tests compare counts
SMALL = ["env=Pendulum-v1", "critics=2", "replay_buffer.batch_size=16", "actor.num_candidates=64"]
SMALL += ["network.critic_hidden=[32]", "network.actor_hidden=[32]", "network.vae_hidden=[32]"]
SMALL += ["loss.num_greedy_samples=16", "loss.num_vae_samples=4"]
SMALL += ["schedule.actor_gradient_steps=2", "schedule.vae_gradient_steps=2"]


def test_a_linear_layer_forward_and_backward_counted_by_hand():
    layer = torch.nn.Linear(3, 5)
    x = torch.randn(8, 3)
    with MatmulFlops() as count:
        y = layer(x)
    assert count.total == 2 * 8 * 3 * 5  # one multiply and one add per weight per sample
    with MatmulFlops() as count:
        y.sum().backward()
    assert count.total == 2 * 8 * 3 * 5  # the weight's gradient; the input needs none


def test_the_update_count_equals_torch_flop_counter_mode_on_cbdpi():
    from omegaconf import OmegaConf

    from cbdpi.builders import make_actor_and_loss, make_env, make_replay_buffer, make_updater

    cfg = compose_config([*SMALL, "compile=false"])
    counts = env_step_flops(cfg)
    env = make_env(cfg.env, 0)
    torch.manual_seed(0)
    _, loss = make_actor_and_loss(cfg, env)
    updater = make_updater(cfg, loss)
    buffer = make_replay_buffer(OmegaConf.merge(cfg, {"replay_buffer": {"capacity": 64}}))
    buffer.extend(env.rollout(64, break_when_any_done=False).reshape(-1))
    with FlopCounterMode(display=False) as reference:
        updater.update(updater.sample(buffer))
    assert counts["update_flops"] == reference.get_total_flops() > 0


def test_counts_follow_gradient_steps_and_critics_and_leave_the_random_stream_alone():
    def update(*extra):
        return env_step_flops(compose_config([*SMALL, *extra]))["update_flops"]

    torch.manual_seed(7)
    expected = torch.rand(3)
    torch.manual_seed(7)
    one, two, three = (update(f"schedule.critic_gradient_steps={n}") for n in (1, 2, 3))
    assert torch.equal(torch.rand(3), expected)  # counting drew from a forked stream
    assert three - two == two - one > 0  # each critic step costs the same
    assert update("critics=4") > update("critics=2")


def _mlp_flops(sizes) -> int:
    """One sample through a multilayer perceptron of these layer sizes: its matrix products."""
    return sum(2 * n_in * n_out for n_in, n_out in zip(sizes, sizes[1:]))


@pytest.mark.parametrize(
    "algo, hidden, outputs",
    [
        ("tqc", "tqc.hidden", 2),
        ("sac_zoo", "sac.hidden", 2),
        ("td3", "td3.hidden", 1),
        ("crossq", "crossq.actor_hidden", 2),
    ],
)
def test_a_peers_acting_step_is_its_actor_and_its_update_grows_with_the_batch(algo, hidden, outputs):
    from omegaconf import OmegaConf

    cfg = compose_config(["env=Pendulum-v1", f"algo={algo}"])
    counts = env_step_flops(cfg)
    # one Pendulum observation (3) through the actor: a Gaussian's mean and scale, or TD3's action
    assert counts["act_flops"] == _mlp_flops([3, *OmegaConf.select(cfg, hidden), outputs])
    batch = cfg.replay_buffer.batch_size
    doubled = env_step_flops(
        compose_config(["env=Pendulum-v1", f"algo={algo}", f"replay_buffer.batch_size={2 * batch}"])
    )
    assert doubled["update_flops"] == 2 * counts["update_flops"] > 0  # every product of an update is per sample
    assert counts["env_step_flops"] == counts["update_flops"] + counts["act_flops"]  # one update per frame


def test_the_command_refuses_an_out_of_range_setting_with_one_line(capsys):
    from cbdpi import cost

    assert cost.main(["critics=0"]) == 2
    assert capsys.readouterr().err == "cbdpi: error: critics=0: needs at least 1 critic\n"
