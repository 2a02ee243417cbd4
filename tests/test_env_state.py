"""Resuming a running episode by replay (cbdpi/env_state.py), for an env whose simulator carries
state from one episode to the next (Gymnasium's Box2D envs)."""

import gymnasium
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from cbdpi.builders import make_base_env, make_env, new_world_per_episode
from cbdpi.env_state import NewWorldPerEpisode, env_state, restore_env
from cbdpi.errors import ConfigError
from conftest import ReachTargetEnv, compose_config


def play_episodes(env, episodes: int, extra_steps: int):
    """Random actions through ``episodes`` whole episodes and ``extra_steps`` into the next."""
    td, done = env.reset(), 0
    while done < episodes:
        out, td = env.step_and_maybe_reset(env.rand_action(td))
        done += int(out["next", "done"].item())
    for _ in range(extra_steps):
        td = env.step_and_maybe_reset(env.rand_action(td))[1]
    return td


@pytest.mark.parametrize("earlier_episodes", [1, 2])
def test_box2d_episode_replays_exactly_after_earlier_episodes(earlier_episodes):
    # BipedalWalker's physics world outlives an episode; replaying the current episode in a new
    # env reproduced it only with a new world per episode (here a reused world differed from the
    # first restored observation on, after one earlier episode)
    cfg = compose_config(["env=BipedalWalker-v3"])
    env = make_env(cfg.env, 3)
    torch.manual_seed(earlier_episodes)
    td = play_episodes(env, earlier_episodes, extra_steps=25)
    state = env_state(env)
    copy = make_env(cfg.env, 99)  # another seed and no history: only the restored state can agree
    td_copy = restore_env(copy, state)
    assert torch.equal(td_copy["observation"], td["observation"])
    for _ in range(40):
        action = env.action_spec.rand()
        out, td = env.step_and_maybe_reset(td.set("action", action))
        out_copy, td_copy = copy.step_and_maybe_reset(td_copy.set("action", action))
        assert torch.equal(out["next", "observation"], out_copy["next", "observation"])
        assert torch.equal(out["next", "reward"], out_copy["next", "reward"])


def test_which_envs_get_a_new_world_per_episode():
    def wrapped(*overrides):
        return isinstance(make_base_env(compose_config(list(overrides)).env)._env, NewWorldPerEpisode)

    assert wrapped("env=BipedalWalker-v3")  # auto: Box2D
    assert not wrapped("env=Pendulum-v1")  # auto: classic control holds nothing across resets
    assert not wrapped("env=BipedalWalker-v3", "env.new_world_per_episode=false")
    assert wrapped("env=Pendulum-v1", "env.new_world_per_episode=true")
    cfg = OmegaConf.create({"name": "reach", "new_world_per_episode": True})
    with pytest.raises(ConfigError, match=r"^env.new_world_per_episode=true: env.name='reach' is not a Gymnasium env"):
        new_world_per_episode(cfg, ReachTargetEnv())
    assert not new_world_per_episode(
        OmegaConf.create({"name": "reach", "new_world_per_episode": "auto"}), ReachTargetEnv()
    )


def test_a_new_world_keeps_the_random_generator_and_the_start_states():
    env = NewWorldPerEpisode(gymnasium.make("BipedalWalker-v3"))
    plain = gymnasium.make("BipedalWalker-v3")
    first, _ = env.reset(seed=5)
    assert np.array_equal(first, plain.reset(seed=5)[0])
    generator, world = env.unwrapped.np_random, env.unwrapped.world
    env.step(env.action_space.sample())
    second, _ = env.reset()  # no seed: the same generator goes on drawing the terrain
    assert env.unwrapped.np_random is generator and env.unwrapped.world is not world
    plain.step(env.action_space.sample())
    assert np.array_equal(second, plain.reset()[0])  # the first observation reads the new terrain only
