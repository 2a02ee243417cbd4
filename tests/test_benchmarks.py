"""The benchmark scripts' measuring parts run and report their figures (tiny sizes, in this
process; no timing or memory figure is checked)."""

import argparse

from conftest import load_benchmark


def test_memory_benchmark_parts_report_acting_and_probe_rss():
    memory = load_benchmark("memory")
    args = argparse.Namespace(observations=100, calls=2, call_observations=10)
    act, probe = memory.part_act(args), memory.part_probe(args)
    assert act["act_observations"] == 100 and act["act_peak_rss_mb"] >= act["act_rss_before_mb"] > 0
    assert probe["probe_calls"] == 2 and probe["probe_rss_after_mb"] > 0


def test_the_adam_fit_benchmark_times_variants_that_take_the_same_steps():
    import copy

    import torch

    from cbdpi.algo.fit import AdamFit, OptimizerFit
    from cbdpi.algo.reference import random_batch

    bench = load_benchmark("adam_fit")
    args = argparse.Namespace(critics=2, batch=8, hidden=16, obs_dim=3, action_dim=2)
    loss, updater = bench.build(args, compile=False)
    calls = bench.captured_fit_calls(loss, updater, random_batch(2, 8, 3, 2))
    assert set(calls) == {"critic", "actor", "vae"}  # every fit of an update, with its own data
    variants = [
        lambda m, f: AdamFit(m, f, 1e-2),
        lambda m, f: bench.HandWrittenAdamFit(m, f, 1e-2),
        lambda m, f: OptimizerFit(m, f, 1e-2),
        lambda m, f: bench.ForeachOptimFit(m, f, 1e-2, compile=False),
    ]
    for name, (fit, data) in calls.items():
        after = []
        for make in variants:
            module = copy.deepcopy(fit.module)
            make(module, fit.loss_fn)(*data, steps=3)
            after.append(torch.cat([p.detach().flatten() for p in module.parameters()]))
        start = torch.cat([p.detach().flatten() for p in fit.module.parameters()])
        assert not torch.allclose(after[0], start), name  # the steps moved the parameters
        for other in after[1:]:
            torch.testing.assert_close(other, after[0], rtol=1e-4, atol=1e-5, msg=name)
