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
