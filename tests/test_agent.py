"""The README's Python snippet runs (shortened) on the fast path train.py uses, with no warning."""

import warnings

import pytest

from cbdpi.algo.fit import AdamFit
from conftest import TINY, load_benchmark

# the sizes of TINY, without its compile=false: the snippet must get the compiled path
SIZES = ("critics", "replay_buffer", "schedule", "loss", "actor", "network", "collector.init_random_frames")
SMALL = [o for o in TINY if o.split("=")[0].startswith(SIZES)]


@pytest.mark.slow
def test_readme_snippet_runs_on_the_fast_path_without_warnings():
    code = load_benchmark("train_loop").readme_python_code()  # the benchmark times this code
    assert 'make_cbdpi(env, ["env=Pendulum-v1"])' in code and "total_frames=15_000" in code
    code = code.replace('["env=Pendulum-v1"]', repr(["env=Pendulum-v1", *SMALL]))
    code = code.replace("total_frames=15_000, init_random_frames=1000", "total_frames=60, init_random_frames=20")
    namespace = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exec(compile(code, "README.md", "exec"), namespace)
    relevant = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    assert not relevant, [str(w.message) for w in relevant]
    agent = namespace["agent"]
    assert agent.updater.num_updates == 41  # frames 20..60: the buffer holds a batch from frame 20 on
    assert agent.loss.fused and all(isinstance(fit, AdamFit) for fit in agent.updater.critic_fits)
    assert namespace["metrics"]["loss_critic"].isfinite()


@pytest.mark.parametrize(
    "override, message",
    [
        ("critics=0", "critics=0: needs at least 1 critic"),
        ("replay_buffer.batch_size=big", "replay_buffer.batch_size='big': must be an integer"),
        ("compile=no", "compile='no': must be true or false"),
    ],
)
def test_make_cbdpi_refuses_what_train_py_refuses_with_its_line(override, message):
    from torchrl.envs import GymEnv

    from cbdpi.agent import make_cbdpi
    from cbdpi.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        make_cbdpi(GymEnv("Pendulum-v1"), ["env=Pendulum-v1", override])
    assert str(err.value) == message or str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_make_cbdpi_seeds_as_train_py_does():
    import torch
    from torchrl.envs import GymEnv

    from cbdpi.agent import make_cbdpi

    first = make_cbdpi(GymEnv("Pendulum-v1"), ["env=Pendulum-v1", *TINY, "seed=3"])
    torch.manual_seed(99)  # whatever the process drew before: the configured seed decides
    second = make_cbdpi(GymEnv("Pendulum-v1"), ["env=Pendulum-v1", *TINY, "seed=3"])
    for a, b in zip(first.loss.parameters(), second.loss.parameters(), strict=True):
        assert torch.equal(a, b)
