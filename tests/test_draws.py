"""The random draws of an update, checked by their own statistics: the fast path and the
per-critic reference share ``draw_noise``, so their comparison (test_reference.py) cannot see a
wrong draw. On an asymmetric box (low != -high), as on MountainCar's or a robot's."""

import math

import torch

from cbdpi.algo.actor import DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss, draw_noise
from cbdpi.algo.vae import ConditionalVAE

LOW, HIGH = torch.tensor([-0.5, 2.0]), torch.tensor([1.5, 2.5])  # widths 2 and 0.5, off-centre


def _loss(latent_dim=3):
    box = ActionBox(LOW, HIGH)
    return CBDPILoss(
        DiscriminatorNetwork(4, 2, [16]),
        CriticEnsemble(3, 4, 2, [16], rho=4.0),
        ConditionalVAE(4, box, [16], latent_dim=latent_dim),
        box,
        num_greedy_samples=64,
        num_vae_samples=16,
    )


def _assert_uniform_in_box(actions: torch.Tensor):
    flat = actions.reshape(-1, 2)
    assert len(flat) >= 2000
    assert (flat >= LOW).all() and (flat <= HIGH).all()
    width = HIGH - LOW
    mean, var = flat.mean(0), flat.var(0)
    # uniform on [low, high]: mean (low+high)/2, variance width^2/12; 5 standard errors
    se_mean = width / math.sqrt(12 * len(flat))
    assert ((mean - (LOW + HIGH) / 2).abs() < 5 * se_mean).all(), mean
    assert ((var / (width**2 / 12)) - 1).abs().max() < 0.1, var
    # the extremes reach the box's edges (nothing is squeezed into a smaller box)
    assert ((flat.min(0).values - LOW) < 0.02 * width).all() and ((HIGH - flat.max(0).values) < 0.02 * width).all()


def test_every_uniform_draw_of_an_update_is_uniform_over_the_asymmetric_box():
    torch.manual_seed(0)
    loss = _loss()
    noise = draw_noise(loss, 3, 1000, training_iterations=2)
    assert noise["stabilize_actions"].shape == (2, 3, 1000, 2)
    assert noise["greedy_candidates"].shape == (3, 1000, 64, 2)
    assert noise["counter_examples"].shape == (3, 1000, 2)
    for key in ("stabilize_actions", "greedy_candidates", "counter_examples"):
        _assert_uniform_in_box(noise[key])


def test_the_gaussian_draws_are_standard_normal_and_the_order_a_permutation():
    torch.manual_seed(0)
    loss = _loss(latent_dim=3)
    noise = draw_noise(loss, 3, 400, training_iterations=2)
    assert noise["vae_eps"].shape == (400, 3) and noise["vae_z"].shape == (2, 3, 400, 16, 3)
    for key in ("vae_eps", "vae_z"):
        z = noise[key].reshape(-1)
        assert z.mean().abs() < 5 / math.sqrt(len(z)) and abs(z.std().item() - 1) < 0.03, key
        kurtosis = ((z - z.mean()) ** 4).mean() / z.var() ** 2
        assert abs(kurtosis.item() - 3) < 0.3, key  # Gaussian tails, not uniform or clipped
    assert sorted(noise["actor_order"].tolist()) == [0, 1, 2]


def test_greedy_actions_and_decoded_actions_stay_in_the_asymmetric_box():
    torch.manual_seed(0)
    loss = _loss()
    with torch.no_grad():  # a decoder whose outputs overshoot the box: clipping must hold them
        for p in loss.vae.parameters():
            p.normal_(0, 3.0)
    obs = torch.randn(3, 50, 4)
    noise = draw_noise(loss, 3, 50)
    greedy, _ = loss.greedy_actions_and_spread(obs, noise["greedy_candidates"])
    assert greedy.shape == (3, 50, 2)
    assert (greedy >= LOW).all() and (greedy <= HIGH).all()
    # each greedy action is one of its state's candidates
    matches = (noise["greedy_candidates"] == greedy[:, :, None, :]).all(-1).any(-1)
    assert matches.all()
    decoded = loss.vae.decode(obs[0], noise["vae_z"][0, 0])
    assert (decoded >= LOW).all() and (decoded <= HIGH).all()
    at_edges = (decoded == LOW) | (decoded == HIGH)
    assert at_edges.float().mean() > 0.2  # the overshoot was there, and clipped to the edges
    candidates = loss.vae.decode_candidates(obs[0], noise["vae_z"][0, 0].transpose(-1, -2))
    torch.testing.assert_close(candidates.transpose(-1, -2), decoded, rtol=1e-5, atol=1e-4)
