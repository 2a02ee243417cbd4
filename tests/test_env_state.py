"""Resuming a running episode by replay (cbdpi/env_state.py): in each env family the configs hold,
and for an env whose simulator carries state from one episode to the next (Gymnasium's Box2D envs)."""

import gymnasium
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs import Compose, GymWrapper, InitTracker, RewardSum, StepCounter, TransformedEnv

from cbdpi.builders import make_base_env, make_env, new_world_per_episode
from cbdpi.env_state import EpisodeReplay, NewWorldPerEpisode, env_state, restore_env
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


def replay_matches(new_world: bool, earlier_episodes: int, seed: int) -> bool:
    """Whether a BipedalWalker episode, ``earlier_episodes`` episodes and 25 random steps into the
    env's life, restores by replay in a new env: the restored observation and the next 40 steps."""
    cfg = compose_config(["env=BipedalWalker-v3", f"env.new_world_per_episode={str(new_world).lower()}"])
    env = make_env(cfg.env, 3)
    torch.manual_seed(seed)
    td = play_episodes(env, earlier_episodes, extra_steps=25)
    state = env_state(env)
    assert len(state["actions"]) == 25  # mid-episode
    copy = make_env(cfg.env, 99)  # another seed and no history: only the restored state can agree
    td_copy = restore_env(copy, state)
    if not (torch.equal(td_copy["observation"], td["observation"]) and td_copy["step_count"] == td["step_count"]):
        return False
    for _ in range(40):
        action = env.action_spec.rand()
        out, td = env.step_and_maybe_reset(td.set("action", action))
        out_copy, td_copy = copy.step_and_maybe_reset(td_copy.set("action", action))
        if not (
            torch.equal(out["next", "observation"], out_copy["next", "observation"])
            and torch.equal(out["next", "reward"], out_copy["next", "reward"])
        ):
            return False
    return True


@pytest.mark.parametrize("env_name", ["Pendulum-v1", "cheetah-run"])
def test_a_running_episode_restores_by_replay_in_a_new_env(env_name):
    # Gymnasium's classic control and DeepMind Control; BipedalWalker (Box2D) is the harder case below
    if env_name == "cheetah-run":
        pytest.importorskip("dm_control")
    cfg = compose_config([f"env={env_name}"])
    env = make_env(cfg.env, 3)
    torch.manual_seed(0)
    td = env.reset()
    for _ in range(70):  # mid-episode: Pendulum's episodes last 200 steps, cheetah-run's 1000
        td = env.step_and_maybe_reset(env.rand_action(td))[1]
    state = env_state(env)
    actions = [env.action_spec.rand() for _ in range(20)]
    copy = make_env(cfg.env, 99)  # another seed: only the restored state can make it agree
    td_copy = restore_env(copy, state)
    assert torch.equal(td_copy["observation"], td["observation"])
    assert td_copy["step_count"] == td["step_count"]
    for action in actions:
        out, td = env.step_and_maybe_reset(td.set("action", action))
        out_copy, td_copy = copy.step_and_maybe_reset(td_copy.set("action", action))
        assert torch.equal(out["next", "observation"], out_copy["next", "observation"])
        assert torch.equal(out["next", "reward"], out_copy["next", "reward"])


@pytest.mark.parametrize("earlier_episodes, seed", [(1, 1), (3, 4)])
def test_box2d_episode_replays_exactly_after_earlier_episodes(earlier_episodes, seed):
    # BipedalWalker's physics world outlives an episode: with the world Gymnasium keeps, these
    # episodes replay differently in a new env (the control); with a new world per episode, exactly
    assert not replay_matches(False, earlier_episodes, seed)
    assert replay_matches(True, earlier_episodes, seed)


def test_which_envs_get_a_new_world_per_episode():
    def wrapped(*overrides):
        return isinstance(make_base_env(compose_config(list(overrides)).env)._env, NewWorldPerEpisode)

    assert wrapped("env=BipedalWalker-v3")  # auto: Box2D
    assert not wrapped("env=Pendulum-v1")  # auto: classic control holds nothing across resets
    assert not wrapped("env=BipedalWalker-v3", "env.new_world_per_episode=false")
    assert wrapped("env=Pendulum-v1", "env.new_world_per_episode=true")
    assert not wrapped("env=BipedalWalker-v3", "+env.kwargs.render_mode=rgb_array")  # auto: closing quits pygame
    cfg = OmegaConf.create({"name": "reach", "new_world_per_episode": True})
    with pytest.raises(
        ConfigError, match=r"^env.new_world_per_episode=true: env.name='reach' is not a single Gymnasium"
    ):
        new_world_per_episode(cfg, ReachTargetEnv, {})
    assert not new_world_per_episode(
        OmegaConf.create({"name": "reach", "new_world_per_episode": "auto"}), ReachTargetEnv, {}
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


class ResetCountingEnv(gymnasium.Env):
    """An env with history: an episode lasts 3 steps per reset the env object has done before it,
    so the same episode replayed in a new env ends sooner."""

    observation_space = gymnasium.spaces.Box(-1e6, 1e6, (1,), np.float32)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.resets = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.resets, self.t = self.resets + 1, 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(1, self.t, np.float32), -1.0, self.t >= 3 * self.resets, False, {}


def test_a_replay_that_ends_its_episode_early_resumes_with_a_new_one(capfd):
    def make():
        env = TransformedEnv(
            GymWrapper(ResetCountingEnv()), Compose(EpisodeReplay(), InitTracker(), StepCounter(), RewardSum())
        )
        env.set_seed(0)  # a reset: the next episodes of this env last 6, 9, ... steps
        return env

    env = make()
    td = env.reset()
    for _ in range(6 + 7):  # a 6-step episode, then 7 steps into the 9-step one
        td = env.step_and_maybe_reset(td.set("action", torch.zeros(1)))[1]
    state = env_state(env)
    assert len(state["actions"]) == 7
    restored = restore_env(make(), state)  # this env's episode ends after 6 replayed steps
    assert restored["step_count"].item() == 0 and restored["episode_reward"].item() == 0  # a new episode
    assert "ended its episode after 6 of the 7 steps replayed" in capfd.readouterr().err
