"""The stacked, factorised fast path equals a plain per-critic loop (same weights, same batches,
same random draws, one full Algorithm-1 update), eager and compiled."""

import copy

import pytest
import torch
from tensordict import TensorDict

from cbdpi.algo.loss import draw_noise
from cbdpi.algo.reference import actor_tensors, critic_tensors, random_batch, reference_update, vae_tensors
from cbdpi.algo.updater import CBDPIUpdater
from conftest import make_loss

NC, N, OBS, ACT = 3, 8, 4, 2


def _batch(nc=NC, n=N):
    return random_batch(nc, n, OBS, ACT)


@pytest.mark.parametrize("compile", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["eager", "compiled"])
def test_fast_update_equals_per_critic_reference(compile):
    """Compared: each critic's training targets (Eq. 4 on the executed actions, 3.2.1's snapshot on
    the uniform ones), and every parameter after the update (each depends on the greedy actions,
    Eq. 5 targets, VAE samples of V(s') and the stabilisation targets)."""
    loss = make_loss(num_critics=NC, obs_dim=OBS, action_dim=ACT, hidden=(16,), compile=compile)
    # a trained-looking actor (non-zero output layer) so that Eq. 5 targets differ per sample
    with torch.no_grad():
        for p in loss.actor_network.parameters():
            p.normal_(0, 0.5)
    ref_loss = copy.deepcopy(loss)
    initial = copy.deepcopy(loss)
    batch = _batch()
    noise = draw_noise(loss, NC, N)
    noise["greedy_candidates"] = noise["greedy_candidates"][:, :, :17]
    noise["vae_z"] = noise["vae_z"][..., :9, :]
    # lr 1e-2 rather than 1e-4: Adam is invariant to the gradient's scale, so small errors in the
    # targets only show in the parameters when the steps are large enough to be compared
    lr = 1e-2
    updater = CBDPIUpdater(loss, batch_size=N, compile=compile, critic_lr=lr, actor_lr=lr, vae_lr=lr)
    fast_targets = []  # what the update fits each critic's Q^A on, element by element
    critic_targets = loss.critic_targets

    def recorded_critic_targets(*args):
        actions, targets = critic_targets(*args)
        fast_targets.append(targets.clone())
        return actions, targets

    loss.critic_targets = recorded_critic_targets
    metrics = updater.update(batch, noise)
    ref = reference_update(ref_loss, batch, noise, lr=lr)
    new_a, ref_critics, ref_actor = ref.a_slot, ref.critics, ref.actor

    [targets] = fast_targets
    torch.testing.assert_close(targets, ref.critic_targets, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(metrics["q_target_executed"], ref.critic_targets[..., 0].mean(), atol=1e-6, rtol=1e-6)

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
    # the VAE: the reference trains its own concatenated-input copy; both decoders feed V(s')
    fast_vae, initial_vae = vae_tensors(loss.vae), vae_tensors(initial.vae)
    for part in ("encoder", "decoder"):
        for name, value in ref.vae[part].items():
            fast = fast_vae[part][name]
            torch.testing.assert_close(fast, value.detach(), atol=2e-5, rtol=1e-4, msg=f"vae {part} {name}")
            assert not torch.equal(fast, initial_vae[part][name]), f"vae {part} {name} did not train"
    # the reference reads the fast path's parameters and leaves them as they were
    for p_ref, p_init in zip(ref_loss.parameters(), initial.parameters(), strict=True):
        assert torch.equal(p_ref, p_init)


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


@pytest.mark.slow
def test_bf16_update_takes_the_fp32_step():
    """precision=bf16 computes the critic fits' hidden layers in bf16 (fp32 weights, moments,
    targets and output layer). The Eq. 4 targets are computed before any fit, in fp32: identical.
    Each critic's 10-step update must move Q where the fp32 one does: bf16 rounds each matmul
    input by at most 2^-9 relative, so the gradients, hence Adam's steps, differ by about a
    percent (0.5-4% measured over seeds and sizes); 8% fails on anything broken, e.g. targets or
    Q-values rounded to bf16 (whose error is then the size of the TD residuals being fit)."""
    nc, n, hidden = 3, 64, 64
    fp32 = make_loss(num_critics=nc, obs_dim=OBS, action_dim=ACT, hidden=(hidden,), compile=True)
    low, initial = copy.deepcopy(fp32), copy.deepcopy(fp32)
    batch = _batch(nc, n)
    noise = draw_noise(fp32, nc, n)
    lr = 1e-3
    fast = CBDPIUpdater(fp32, batch_size=n, compile=True, critic_lr=lr, actor_lr=lr, vae_lr=lr)
    bf16 = CBDPIUpdater(low, batch_size=n, compile=True, critic_lr=lr, actor_lr=lr, vae_lr=lr, precision="bf16")
    m_fp32, m_bf16 = fast.update(batch, noise), bf16.update(batch, noise)
    assert torch.equal(m_fp32["q_target_executed"], m_bf16["q_target_executed"])
    torch.testing.assert_close(m_bf16["loss_critic"], m_fp32["loss_critic"], rtol=0.02, atol=1e-6)
    slot = int(fp32.critics.a_slot)
    actions = torch.rand(nc, n, 16, ACT) * 2 - 1  # fresh actions at the batch's states
    with torch.no_grad():
        q_before, q_fp32, q_bf16 = (
            loss.critics.slots[slot](batch["observation"], actions) for loss in (initial, fp32, low)
        )
    error = ((q_bf16 - q_fp32).pow(2).sum((1, 2)) / (q_fp32 - q_before).pow(2).sum((1, 2))).sqrt()
    assert (error < 0.08).all(), f"bf16 moved Q away from the fp32 step by {error.tolist()} (per critic)"
    assert (error > 0).all()  # the bf16 path really ran


def test_bf16_falls_back_to_fp32_where_the_machine_has_no_bf16_units(monkeypatch, capsys):
    from cbdpi import machine

    monkeypatch.setattr(machine, "bf16_supported", lambda device: False)
    assert machine.resolve_precision("bf16", "cpu") == "fp32"
    assert "precision=bf16 needs bf16 units" in capsys.readouterr().err
    assert machine.resolve_precision("fp32", "cpu") == "fp32"
