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
