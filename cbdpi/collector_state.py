"""What a resumed run needs of TorchRL's collector: how far it has collected, and the running
episode it steps from.

The collector's progress (frames and batches collected, each worker's too, and its pool of
trajectory ids) goes through its own ``state_dict``/``load_state_dict``, so a collector built for
the whole run continues where the stopped one was, its warm-up of random frames included. The
episode it steps from is its ``_carrier``, which TorchRL has no public way to set: its
``load_state_dict`` starts a new trajectory, with a new id, where a resumed run replays the
episode under way and goes on with it. ``collector_carrier`` is the one place cbdpi reads that
attribute (and the trajectory pool's, to give the episode its id back), and
``tests/test_adapters.py`` fails when TorchRL renames or drops them.
"""

from __future__ import annotations

import sys

from torchrl.envs import EnvBase

from cbdpi.env_state import restore_env

PROGRESS_KEYS = ("frames", "iter", "traj_pool")
TRAJ_IDS = ("collector", "traj_ids")


def collector_progress(collector) -> dict:
    """The collector's frames and batches so far (and each worker's), its trajectory pool, and
    the id of the trajectory under way, from its ``state_dict`` and its carrier."""
    state = collector.state_dict()
    progress = {key: state[key] for key in PROGRESS_KEYS if key in state}
    for name, worker in state.items():
        if name.startswith("worker") and isinstance(worker, dict):
            progress[name] = {key: worker[key] for key in PROGRESS_KEYS if key in worker}
    carrier = collector_carrier(collector)
    if carrier is not None and TRAJ_IDS in carrier.keys(True):
        progress["traj_ids"] = carrier.get(TRAJ_IDS).clone()
    return progress


def restore_collector_progress(collector, progress: dict) -> None:
    """Set a freshly built collector's progress to ``progress`` (``collector_progress``'s)."""
    state = collector.state_dict()  # the live policy and env states, loaded back as they are
    for name, value in progress.items():
        if name == "traj_ids":
            continue
        if isinstance(value, dict):
            state[name].update(value)
        else:
            state[name] = value
    collector.load_state_dict(state)
    carrier = collector_carrier(collector)
    if "traj_ids" in progress and carrier is not None:  # the episode under way keeps its id
        carrier.set(TRAJ_IDS, progress["traj_ids"])
        collector._traj_pool.load_state_dict(progress["traj_pool"])  # and the next one gets the next


def collector_carrier(collector):
    """The tensordict a single-process collector takes its next step from, or None (a collector
    of several processes keeps it in each)."""
    return getattr(collector, "_carrier", None)


def restore_collector_env(collector, env: EnvBase, state: dict | None) -> None:
    """Put a resumed run's env back mid-episode where the collector steps from (``restore_env``:
    the episode's actions replayed). Where the env cannot be replayed, the run goes on with a new
    episode and says so in one warning line."""
    carrier = collector_carrier(collector)
    if state is not None and carrier is not None:
        carrier.update(restore_env(env, state))
    else:
        print("cbdpi: warning: this env cannot be restored mid-episode; resuming with a new episode", file=sys.stderr)
