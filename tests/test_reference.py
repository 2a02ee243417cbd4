"""The stacked, factorised fast path equals a plain per-critic loop (same weights, same batches,
same random draws, one full Algorithm-1 update), eager and compiled."""

import copy

import pytest
import torch
from tensordict import TensorDict

from cbdpi.reference import actor_tensors, critic_tensors, reference_update
from cbdpi.schedule import CBDPIUpdater
from conftest import make_loss

NC, N, OBS, ACT = 3, 8, 4, 2


def _batch():
    return TensorDict(
        {
            "observation": torch.randn(NC, N, OBS),
            "action": torch.rand(NC, N, ACT) * 2 - 1,
            "next": {
                "observation": torch.randn(NC, N, OBS),
                "reward": torch.randn(NC, N, 1),
                "terminated": torch.rand(NC, N, 1) < 0.3,
            },
        },
        [NC, N],
    )


@pytest.mark.parametrize("compile", [False, True], ids=["eager", "compiled"])
def test_fast_update_equals_per_critic_reference(compile):
    """Compared: Eq. 4 targets, and every parameter after the update (each depends on the greedy
    actions, Eq. 5 targets, VAE samples of V(s') and the stabilisation targets)."""
    loss = make_loss(num_critics=NC, obs_dim=OBS, action_dim=ACT, hidden=(16,), compile=compile)
    # a trained-looking actor (non-zero output layer) so that Eq. 5 targets differ per sample
    with torch.no_grad():
        for p in loss.actor_network.parameters():
            p.normal_(0, 0.5)
    ref_loss = copy.deepcopy(loss)
    initial = copy.deepcopy(loss)
    batch = _batch()
    noise = loss.draw_noise(NC, N)
    noise["greedy_candidates"] = noise["greedy_candidates"][:, :, :17]
    noise["vae_z"] = noise["vae_z"][..., :9, :]
    # lr 1e-2 rather than 1e-4: Adam is invariant to the gradient's scale, so small errors in the
    # targets only show in the parameters when the steps are large enough to be compared
    lr = 1e-2
    updater = CBDPIUpdater(loss, batch_size=N, compile=compile, critic_lr=lr, actor_lr=lr, vae_lr=lr)
    metrics = updater.update(batch, noise)
    new_a, ref_critics, ref_actor, ref_eq4_targets = reference_update(ref_loss, batch, noise, lr=lr)

    # the intermediate quantities: Eq. 4 targets (mean over critics and batch)
    torch.testing.assert_close(metrics["q_target_executed"], ref_eq4_targets.mean(), atol=1e-6, rtol=1e-6)

    assert int(loss.critics.a_slot) == new_a
    for i in range(NC):
        fast = critic_tensors(loss.critics.slots[new_a], i)
        before = critic_tensors(initial.critics.slots[new_a], i)
        for name, value in ref_critics[i].items():
            torch.testing.assert_close(fast[name], value.detach(), atol=2e-5, rtol=1e-4, msg=f"critic {i} {name}")
            assert not torch.equal(fast[name], before[name]), f"critic {i} {name} did not train"
        # Q^B is not touched by the update
        untouched = critic_tensors(loss.critics.slots[1 - new_a], i)
        original = critic_tensors(initial.critics.slots[1 - new_a], i)
        for name in untouched:
            assert torch.equal(untouched[name], original[name])
    for name, value in actor_tensors(loss.actor_network).items():
        torch.testing.assert_close(value, ref_actor[name].detach(), atol=2e-5, rtol=1e-4, msg=f"actor {name}")
    for p_fast, p_ref, p_init in zip(loss.vae.parameters(), ref_loss.vae.parameters(), initial.vae.parameters()):
        torch.testing.assert_close(p_fast, p_ref, atol=2e-5, rtol=1e-4)
        assert not torch.equal(p_fast, p_init)


def test_two_updates_swap_roles_back_and_train_the_other_slot():
    loss = make_loss(num_critics=2)
    initial = copy.deepcopy(loss)
    updater = CBDPIUpdater(loss, batch_size=6)
    batch = TensorDict(
        {
            "observation": torch.randn(2, 6, 5),
            "action": torch.rand(2, 6, 2),
            "next": {
                "observation": torch.randn(2, 6, 5),
                "reward": torch.randn(2, 6, 1),
                "terminated": torch.zeros(2, 6, 1, dtype=torch.bool),
            },
        },
        [2, 6],
    )
    updater.update(batch)
    assert int(loss.critics.a_slot) == 1
    assert torch.equal(loss.critics.slots[0].value.weights[0], initial.critics.slots[0].value.weights[0])
    updater.update(batch)
    assert int(loss.critics.a_slot) == 0
    assert not torch.equal(loss.critics.slots[0].value.weights[0], initial.critics.slots[0].value.weights[0])
