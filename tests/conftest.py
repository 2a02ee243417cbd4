import pytest
import torch

from cbdpi.actor import DiscriminatorNetwork
from cbdpi.box import ActionBox
from cbdpi.critics import CriticEnsemble
from cbdpi.loss import CBDPILoss
from cbdpi.vae import ConditionalVAE


def make_loss(num_critics=3, obs_dim=5, action_dim=2, hidden=(16,), rho=4.0, compile=False, **kwargs):
    box = ActionBox(-torch.ones(action_dim), torch.ones(action_dim))
    return CBDPILoss(
        DiscriminatorNetwork(obs_dim, action_dim, list(hidden)),
        CriticEnsemble(num_critics, obs_dim, action_dim, list(hidden), rho),
        ConditionalVAE(obs_dim, box, list(hidden), latent_dim=3),
        box,
        compile=compile,
        **kwargs,
    )


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
