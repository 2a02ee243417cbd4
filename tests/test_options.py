"""What each less-used option changes: one cheap check per option."""

import copy
import math
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from cbdpi.algo.loss import draw_noise
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.algo.vae import ConditionalVAE
from cbdpi.run import train
from conftest import TINY, compose_config, make_loss

NC, N = 3, 8


def _batch():
    return TensorDict(
        {
            "observation": torch.randn(NC, N, 5),
            "action": torch.rand(NC, N, 2) * 2 - 1,
            "next": {
                "observation": torch.randn(NC, N, 5),
                "reward": torch.randn(NC, N, 1),
                "terminated": torch.zeros(NC, N, 1, dtype=torch.bool),
            },
        },
        [NC, N],
    )


def _record_actor_fits(updater):
    calls = []
    fit = updater.actor_fit

    def recording(obs, actions, targets, steps):
        calls.append(obs.shape[0])
        return fit(obs, actions, targets, steps=steps)

    updater.actor_fit = recording
    return calls


def test_actor_update_batched_pools_all_critics_batches_into_one_fit():
    sequential = CBDPIUpdater(make_loss(num_critics=NC), batch_size=N)
    batched = CBDPIUpdater(make_loss(num_critics=NC), batch_size=N, actor_update="batched")
    calls_seq, calls_bat = _record_actor_fits(sequential), _record_actor_fits(batched)
    sequential.update(_batch())
    batched.update(_batch())
    assert calls_seq == [N] * NC  # one fit per critic, in turn (Algorithm 1)
    assert calls_bat == [NC * N]


def test_two_training_iterations_swap_twice_and_train_both_slots():
    loss = make_loss(num_critics=NC)
    before = copy.deepcopy(loss)
    updater = CBDPIUpdater(loss, batch_size=N, training_iterations=2)
    fit_losses = []
    for i, fit in enumerate(updater.critic_fits):

        def recording(*data, steps, fit=fit):
            fit_losses.append(fit(*data, steps=steps))
            return fit_losses[-1]

        updater.critic_fits[i] = recording
    metrics = updater.update(_batch())
    assert len(fit_losses) == 2  # the loss reported is both networks' mean, not the last one's
    torch.testing.assert_close(metrics["loss_critic"], (fit_losses[0] + fit_losses[1]) / 2 / NC)
    assert int(loss.critics.a_slot) == int(before.critics.a_slot)  # swapped twice
    for slot, old in zip(loss.critics.slots, before.critics.slots, strict=True):
        assert not torch.equal(slot.advantage.w_input, old.advantage.w_input)  # each slot was Q^A once
    noise = draw_noise(loss, NC, N, training_iterations=2)
    assert noise["vae_z"].shape[0] == 2 and noise["stabilize_actions"].shape[0] == 2  # fresh draws per iteration


def test_plain_critics_without_the_dueling_head_train_and_are_unbounded():
    loss = make_loss(num_critics=NC, rho=1.0)
    plain = make_loss(num_critics=NC, rho=1.0)
    plain.critics.slots = torch.nn.ModuleList(
        type(slot)(NC, 5, 2, [16], rho=1.0, dueling=False) for slot in loss.critics.slots
    )
    assert all(slot.value is None for slot in plain.critics.slots)
    with torch.no_grad():
        plain.critics.q_a.advantage.rest.biases[-1].fill_(50.0)  # a dueling Q could never exceed V(s)
    q = plain.critics.q_a(torch.randn(NC, N, 5), torch.rand(NC, N, 4, 2))
    assert (q > 40).all()
    before = copy.deepcopy(plain)
    CBDPIUpdater(plain, batch_size=N).update(_batch())
    trained = plain.critics.slots[int(plain.critics.a_slot)].advantage.w_input
    assert not torch.equal(trained, before.critics.slots[int(plain.critics.a_slot)].advantage.w_input)


def test_kl_reduction_sum_is_latent_dim_times_the_mean():
    loss = make_loss()
    box = loss.action_box
    mean_vae = ConditionalVAE(5, box, [16], latent_dim=3, kl_reduction="mean")
    sum_vae = copy.deepcopy(mean_vae)
    sum_vae.kl_reduction = "sum"
    obs, action, eps = torch.randn(10, 5), torch.rand(10, 2), torch.randn(10, 3)
    _, recon_mean, kl_mean = mean_vae.loss(obs, action, eps)
    _, recon_sum, kl_sum = sum_vae.loss(obs, action, eps)
    assert torch.equal(recon_mean, recon_sum)
    torch.testing.assert_close(kl_sum, 3 * kl_mean)
    assert kl_mean > 0


def _tiny(*extra):
    # threads=1: tiny networks, as fast on one thread, and no OpenMP pool stalled by a busy machine
    return compose_config(["env=Pendulum-v1", *TINY, "threads=1", "eval.interval=0", "checkpoint.interval=0", *extra])


@pytest.mark.slow
def test_updates_per_batch_runs_that_many_updates_per_collected_batch(tmp_path):
    # one update per batch makes 41 (frames 20..60): test_a_run_driven_batch_by_batch...
    twice = train(_tiny("logger.backend=none", "schedule.updates_per_batch=2"), str(tmp_path))
    assert twice["updates"] == 82


@pytest.mark.slow
def test_tensorboard_logger_records_the_training_scalars_at_their_frames(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train(_tiny("logger.backend=tensorboard"), str(tmp_path))
    [events] = Path(tmp_path).rglob("events.out.tfevents.*")
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    # every logger.log_interval (10) frames from the first update (frame 20): the update count then
    assert [(e.step, e.value) for e in accumulator.Scalars("train/updates")] == [
        (20, 1.0),
        (30, 11.0),
        (40, 21.0),
        (50, 31.0),
        (60, 41.0),
    ]
    for tag in ("train/loss_critic", "train/loss_actor", "train/loss_vae"):
        scalars = accumulator.Scalars(tag)
        assert [e.step for e in scalars] == [20, 30, 40, 50, 60] and all(math.isfinite(e.value) for e in scalars), tag


def test_a_run_driven_batch_by_batch_is_the_run_train_py_makes(tmp_path):
    from cbdpi.run import Run

    cfg = compose_config(["env=Pendulum-v1", *TINY, "threads=1"])
    run = Run(cfg, str(tmp_path))
    for data in run.collector:
        run.step(data)
    summary = run.finish()
    assert summary["frames"] == 60 and summary["updates"] == 41  # updates from frame 20 on
    assert [frame for frame, _ in summary["eval_returns"]] == [30, 60]
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "checkpoints" / "LATEST").is_file()


def test_training_episodes_log_their_length_and_whether_the_env_ended_them(tmp_path):
    from cbdpi.run import Run

    run = Run(_tiny("logger.backend=none", "env.max_episode_steps=15"), str(tmp_path))
    ends = []
    for data in run.collector:
        metrics = run.step(data)
        if "train/episode_return" in metrics:
            ends.append((run.counters.frames, metrics["train/episode_length"], metrics["train/episode_terminated"]))
    # Pendulum never terminates: every episode is cut by the 15-step limit
    assert ends == [(15, 15.0, 0.0), (30, 15.0, 0.0), (45, 15.0, 0.0), (60, 15.0, 0.0)]
    data = data.clone()  # an episode the env ended at its 7th step
    data["next", "terminated"][:] = True
    data["next", "done"][:] = True
    data["next", "step_count"][:] = 7
    metrics = run.step(data)
    assert metrics["train/episode_terminated"] == 1.0 and metrics["train/episode_length"] == 7.0
    assert metrics["train/episodes_ended"] == 1
    # one batch that ended three episodes (lengths 7, 15, 11), the env two of them: their means
    batch = torch.cat([data] * 4).clone()
    batch["next", "done"][:] = torch.tensor([True, True, False, True]).unsqueeze(-1)
    batch["next", "terminated"][:] = torch.tensor([True, False, False, True]).unsqueeze(-1)
    batch["next", "step_count"][:] = torch.tensor([7, 15, 3, 11]).unsqueeze(-1)
    batch["next", "episode_reward"][:] = torch.tensor([-10.0, -40.0, -99.0, -70.0]).unsqueeze(-1)
    metrics = run.step(batch)
    assert metrics["train/episodes_ended"] == 3 and metrics["train/episode_length"] == 11.0
    assert metrics["train/episode_terminated"] == pytest.approx(2 / 3) and metrics["train/episode_return"] == -40.0
