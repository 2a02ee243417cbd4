"""The shared conditional VAE learns a simple state-conditional action distribution."""

import torch

from cbdpi.algo.box import ActionBox
from cbdpi.algo.fit import OptimizerFit
from cbdpi.algo.loss import vae_elbo_loss
from cbdpi.algo.vae import ConditionalVAE


def test_vae_learns_state_conditional_actions():
    box = ActionBox(-torch.ones(1), torch.ones(1))
    vae = ConditionalVAE(1, box, [64], latent_dim=2)
    fit = OptimizerFit(vae, vae_elbo_loss, lr=3e-3)
    for _ in range(600):
        s = torch.randint(0, 2, (256, 1)).float() * 2 - 1  # s in {-1, +1}
        a = 0.6 * s + 0.05 * torch.randn(256, 1)  # executed actions cluster at +-0.6
        fit(s, a, torch.randn(256, 2), steps=1)
    with torch.no_grad():
        for state in (-1.0, 1.0):
            samples = vae.decode(torch.tensor([[state]]), vae.sample_latent(1, 500))[0, :, 0]
            assert abs(samples.mean().item() - 0.6 * state) < 0.1, (state, samples.mean())
            assert samples.std().item() < 0.25  # not the uniform box (std 0.58)


def test_decoded_actions_are_clipped_to_the_box_and_latent_clip():
    box = ActionBox(-torch.ones(2), torch.ones(2))
    vae = ConditionalVAE(3, box, [16], latent_dim=4, latent_clip=0.5)
    with torch.no_grad():
        vae.decoder.rest.biases[-1].fill_(5.0)
    assert (vae.decode(torch.randn(7, 3), torch.randn(7, 9, 4)) == 1.0).all()
    z = vae.sample_latent(1000)
    assert z.abs().max() <= 0.5
