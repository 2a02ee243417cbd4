"""The benchmark scripts' measuring parts run and measure what they report (tiny sizes, in this
process; no timing or memory figure of the code they measure is checked)."""

import argparse
import json
import subprocess
import sys

from conftest import ROOT, load_benchmark


def test_the_memory_benchmarks_rss_readings_follow_memory_the_process_writes():
    # In a fresh interpreter with the collector off: in the test process, memory that other tests
    # left for the garbage collector can be returned between two readings (a run read 81 MB for 100).
    script = """
import gc, json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import memory
gc.collect(); gc.disable()
before = memory.rss_mb()
block = np.ones(100 * 2**20 // 8)  # 100 MB, every page written: resident
during = memory.rss_mb()
reserved = np.empty(100 * 2**20 // 8)  # 100 MB never written: in the address space, not resident
after_reserve = memory.rss_mb()
del block, reserved
print(json.dumps([before, during, after_reserve, memory.peak_rss_mb()]))
"""
    out = subprocess.run([sys.executable, "-c", script, str(ROOT / "benchmarks")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    before, during, after_reserve, peak = json.loads(out.stdout.strip().splitlines()[-1])
    assert 90 <= during - before <= 130, (before, during)  # MB, give or take the allocator's own pages
    assert after_reserve - during < 10
    assert peak >= during  # the peak covers it, however much of it malloc keeps


def test_the_memory_benchmarks_parts_report_every_figure_for_the_sizes_asked():
    memory = load_benchmark("memory")
    args = argparse.Namespace(observations=100, calls=3, call_observations=10)
    act, probe = memory.part_act(args), memory.part_probe(args)
    assert act["act_observations"] == 100 and (probe["probe_calls"], probe["probe_observations_per_call"]) == (3, 10)
    readings = [v for k, v in {**act, **probe}.items() if k.endswith("_mb")]
    assert len(readings) == 7 and all(isinstance(v, float) for v in readings)  # none missing (None)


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
