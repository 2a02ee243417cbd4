"""How an env's episodes end, in one place: a training episode the env terminated is named by what
the env did (a fall, a goal), one it did not terminate by ``time limit``. What the run logs per
episode (``cbdpi.episode_log``) and what the analysis counts as a fall both read this table.

What each env does (Gymnasium's code):

- BipedalWalker-v3: an empty info dict; on a fall (the hull touches the ground, or the walker
  leaves the left edge) the step's reward is set to exactly -100 and the episode terminates;
  reaching the far end terminates it with no penalty; 1600 steps truncate it.
- LunarLanderContinuous-v3: a crash or flying off the screen sets the reward to -100 and
  terminates; coming to rest on the ground sets it to +100 and terminates.
- InvertedPendulum-v5: terminated means the pole fell.
- Hopper-v5: terminated means unhealthy (its default terminate_when_unhealthy): the torso below
  the healthy height or tilted past the healthy angle, or a state past its healthy range: it fell.
- Swimmer-v5: never terminates.
- MountainCarContinuous-v0: terminated means the car reached the goal.
- Pendulum-v1: never terminates.

An env not listed here has no falls: its terminated episodes are ``terminated``, nothing more.
Free of torch and pandas, so both the training run and the analysis import it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

FALL = "fall"
TIME_LIMIT = "time limit"  # truncated: the env's limit (or the collector's) ended it, not the env
TERMINATED = "terminated"  # terminated by an env that does not say why


@dataclass(frozen=True)
class EnvEndings:
    """``classify(last reward)``: the name of a terminated episode's ending; ``falls``: the
    endings that count as falls (empty: the env has no falls column)."""

    classify: Callable[[float], str]
    falls: frozenset[str] = frozenset()


def _by_penalty(below: str, other: str, bonus: str | None = None) -> Callable[[float], str]:
    # these envs set (not add) the reward of the final step: exactly -100 or +100
    return lambda reward: below if reward == -100.0 else bonus if bonus and reward == 100.0 else other


_WALKER = EnvEndings(_by_penalty(FALL, "far end"), frozenset({FALL}))
ENDINGS: dict[str, EnvEndings] = {
    "BipedalWalker-v3": _WALKER,
    "BipedalWalkerHardcore-v3": _WALKER,
    "LunarLanderContinuous-v3": EnvEndings(_by_penalty("crash", TERMINATED, "landed"), frozenset({"crash"})),
    "InvertedPendulum-v5": EnvEndings(lambda reward: FALL, frozenset({FALL})),
    "Hopper-v5": EnvEndings(lambda reward: FALL, frozenset({FALL})),
    "Swimmer-v5": EnvEndings(lambda reward: TERMINATED),  # never called: it never terminates
    "MountainCarContinuous-v0": EnvEndings(lambda reward: "goal"),
    "Pendulum-v1": EnvEndings(lambda reward: TERMINATED),  # never called: it never terminates
}

# The most a fall can score, for logs that hold no ending (per-batch means): a terminated episode
# that scored more cannot have been a fall. BipedalWalker-v3's return is its shaping's gain (130
# per unit of hull progress over a 30-unit scale: 130 x 84 / 30 = 364 from the start to the far
# end, less its torque costs) with the fall's step at -100 instead: at most 364 - 100 = 264.
FALL_RETURN_MAX: dict[str, float] = {"BipedalWalker-v3": 264.0}


def ending(env: str, terminated: bool, last_reward: float) -> str:
    """How an episode of ``env`` ended, from its final step."""
    if not terminated:
        return TIME_LIMIT
    known = ENDINGS.get(env)
    return known.classify(float(last_reward)) if known else TERMINATED


def fall_endings(env: str) -> frozenset[str]:
    """The endings of ``env`` that are falls; empty where it has none or is not listed."""
    known = ENDINGS.get(env)
    return known.falls if known else frozenset()


def has_falls(env: str) -> bool:
    return bool(fall_endings(env))
