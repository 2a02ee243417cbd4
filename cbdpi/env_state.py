"""Saving and restoring a running environment, for exact resume.

A simulator's state (Box2D bodies, MuJoCo data) is not serialisable in general: TorchRL's
collectors start a fresh trajectory on ``load_state_dict``. Resuming mid-episode exactly is still
possible for any env that is deterministic given its random generator and its actions (every Gym
classic-control env and every DeepMind Control task): remember the env's random state just before
the current episode's reset and the actions taken since, and on resume restore that random state,
reset, and replay the actions. The env is then in the state it was in when the checkpoint was
written, its random generator too, and so are TorchRL's transforms (step count, episode return),
since the replay goes through them.

Gymnasium's Box2D envs keep one physics world for the life of the env, and it carries state from
one episode to the next, so an episode depends on every episode before it and a replay in a new
env does not reproduce it; ``NewWorldPerEpisode`` gives such an env a new world at every reset,
after which an episode depends only on the random state at its reset and its actions.
"""

from __future__ import annotations

import copy
import sys

import gymnasium
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase
from torchrl.envs.utils import step_mdp


def _random_source(base_env: EnvBase):
    """The object holding the wrapped simulator's random state and how to read/write it, or None.

    Gymnasium envs draw from ``env.unwrapped.np_random`` (a numpy Generator); dm_control tasks from
    ``env.task.random`` (a numpy RandomState).
    """
    if isinstance(base_env, BatchedEnvBase):  # sub-envs live elsewhere (other processes)
        return None
    inner = getattr(base_env, "_env", None)
    if inner is None:
        return None
    unwrapped = getattr(inner, "unwrapped", inner)
    if hasattr(unwrapped, "np_random"):
        generator = unwrapped.np_random  # gymnasium creates it on first access if unseeded

        def get():
            return copy.deepcopy(generator.bit_generator.state)

        def put(state):
            generator.bit_generator.state = copy.deepcopy(state)

        return get, put
    task = getattr(inner, "task", None)
    if task is not None and hasattr(getattr(task, "random", None), "get_state"):
        return (lambda: task.random.get_state()), (lambda state: task.random.set_state(state))
    return None


class NewWorldPerEpisode(gymnasium.Wrapper):
    """Rebuilds the wrapped Gymnasium env (``gymnasium.make`` of its spec) at every reset, handing
    the new one the old one's random generator (the same object, so seeding and restoring it act
    as they would on an env that lives on).

    For simulators that carry state across resets, such as Box2D's world (each reset destroys and
    recreates the bodies, but the same random state and actions after other episodes give another
    trajectory): with a new world per episode an episode is a function of the random state at its
    reset and its actions, which exact resume (``restore_env``) needs.
    Costs one ``gymnasium.make`` per episode.
    """

    def reset(self, **kwargs):
        generator = self.env.unwrapped.np_random
        spec = self.env.spec
        self.env.close()
        self.env = gymnasium.make(spec, disable_env_checker=True)
        self.env.unwrapped.np_random = generator
        return self.env.reset(**kwargs)


def carries_state_across_episodes(spec: gymnasium.envs.registration.EnvSpec) -> bool:
    """Whether the env of ``spec`` is one of Gymnasium's Box2D envs (BipedalWalker, LunarLander,
    CarRacing), whose physics world outlives an episode."""
    entry_point = spec.entry_point if isinstance(spec.entry_point, str) else spec.entry_point.__module__
    return entry_point.startswith("gymnasium.envs.box2d")


class EpisodeReplay(Transform):
    """Remembers what an exact resume needs: the env's random state before the current episode's
    reset and the actions taken since. ``env_state(env)`` / ``restore_env(env, state)`` use it.

    Costs one small copy per step into a preallocated buffer (grown by doubling), emptied at every
    reset, so it never holds more than one episode. One buffer rather than one small tensor per
    step: small long-lived allocations between the actor's large short-lived ones fragment
    glibc's heap (a 999-step MountainCar episode grew the process by gigabytes).
    """

    def __init__(self):
        super().__init__(in_keys=[], out_keys=[])
        self.rng_before_reset = None
        self._buffer: torch.Tensor | None = None  # [capacity, *action shape]
        self._length = 0

    @property
    def actions(self) -> list[torch.Tensor]:
        """The actions taken since the last reset, oldest first (copies)."""
        if self._length == 0:
            return []
        return list(self._buffer[: self._length].clone().unbind(0))

    def _source(self):
        return _random_source(self.parent.base_env) if self.parent is not None else None

    def _reset_env_preprocess(self, tensordict):
        source = self._source()
        self.rng_before_reset = source[0]() if source is not None else None
        self._length = 0
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach()
        buffer = self._buffer
        if buffer is None:
            buffer = self._buffer = action.new_empty((1024, *action.shape))
        if self._length == buffer.shape[0]:
            grown = buffer.new_empty((2 * buffer.shape[0], *buffer.shape[1:]))
            grown[: self._length] = buffer
            buffer = self._buffer = grown
        buffer[self._length].copy_(action)
        self._length += 1
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        return observation_spec


def episode_replay(env: EnvBase) -> EpisodeReplay | None:
    if isinstance(env, TransformedEnv):
        for transform in env.transform:
            if isinstance(transform, EpisodeReplay):
                return transform
    return None


def env_state(env: EnvBase) -> dict | None:
    """What ``restore_env`` needs to put a fresh copy of ``env`` where ``env`` is now, or None
    where the env does not support it (batched envs, simulators without a known random source)."""
    replay = episode_replay(env)
    source = replay._source() if replay is not None else None
    if source is None or replay.rng_before_reset is None:
        return None
    get_rng, _ = source
    return {
        "rng_before_reset": copy.deepcopy(replay.rng_before_reset),
        "actions": replay.actions,  # already copies
        "rng_now": get_rng(),
    }


@torch.no_grad()
def restore_env(env: EnvBase, state: dict) -> TensorDictBase:
    """Reset ``env`` with the saved random state and replay the saved actions; returns the
    tensordict a collector would hold at that point (observation, step count, episode return)."""
    replay = episode_replay(env)
    _, put = replay._source()
    put(state["rng_before_reset"])
    td = env.reset()
    actions = state["actions"]
    for step, action in enumerate(actions):
        td.set("action", action.clone())
        td = env.step(td)
        ended = bool(td["next", "done"].any())
        td = step_mdp(td, exclude_action=True)
        if ended and step < len(actions) - 1:
            # the episode went another way than it did (a simulator with state the replay cannot
            # restore): stepping an ended episode on would add made-up steps to its return
            print(
                f"cbdpi: warning: the env ended its episode after {step + 1} of the {len(actions)} steps "
                "replayed, so it did not replay exactly; resuming with a new episode",
                file=sys.stderr,
            )
            return env.reset()
    put(state["rng_now"])  # identical after the replay for deterministic envs; set it anyway
    return td
