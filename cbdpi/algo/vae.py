"""The shared conditional VAE G = (E, D) of paper 3.1.1, trained with Eq. 3.

It learns the distribution of executed actions given a state; its decoder proposes the 50 actions
over which V(s') is maximised in Eq. 4 (the BCQ idea: only query Q where it was trained).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cbdpi.algo.box import ActionBox
from cbdpi.algo.config import KLReduction
from cbdpi.algo.stacked import StackedStateInputMLP

# Clamp of log sigma^2, as BCQ clamps log sigma to [-4, 15]: keeps exp() finite early on.
LOG_VAR_MIN, LOG_VAR_MAX = -8.0, 30.0


class ConditionalVAE(nn.Module):
    """Encoder ``E(s, a) -> (mu, log sigma^2)``, decoder ``D(s, z) -> a`` (linear outputs).

    The paper's encoder outputs sigma^2 with a linear activation; we output log sigma^2 (also
    linear), the usual way to keep the variance positive. ``clip_actions`` clips decoded actions
    to the action box (the decoder's output is linear and can leave it); ``latent_clip`` clips
    prediction-mode noise to ``[-c, c]`` as BCQ does (``None``: plain z ~ N(0, 1), the paper).
    ``kl_reduction``: ``mean`` averages the KL term over batch and latent dimensions (BCQ's loss,
    which Eq. 3 writes with 1/N); ``sum`` sums over latent dimensions and averages over the batch.
    """

    def __init__(
        self,
        obs_dim: int,
        action_box: ActionBox,
        hidden_sizes: Sequence[int] = (256,),
        latent_dim: int = 8,
        kl_weight: float = 0.5,
        kl_reduction: str = "mean",
        clip_actions: bool = True,
        latent_clip: float | None = None,
    ):
        super().__init__()
        kl_reduction = KLReduction(kl_reduction).value  # a ValueError naming the allowed values
        self.action_box = action_box
        self.latent_dim = latent_dim
        self.kl_weight = kl_weight
        self.kl_reduction = kl_reduction
        self.clip_actions = clip_actions
        self.latent_clip = latent_clip
        action_dim = action_box.dim
        self.encoder = StackedStateInputMLP(1, obs_dim, action_dim, hidden_sizes, 2 * latent_dim)
        self.decoder = StackedStateInputMLP(1, obs_dim, latent_dim, hidden_sizes, action_dim)

    def encode(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs: [B, obs_dim], action: [B, action_dim] -> mu, log_var: [B, latent]``."""
        out = self.encoder(obs.unsqueeze(0), action.unsqueeze(0).unsqueeze(2))[0, :, 0]
        mu, log_var = out.chunk(2, dim=-1)
        return mu, log_var.clamp(LOG_VAR_MIN, LOG_VAR_MAX)

    def decode(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``obs: [B, obs_dim], z: [B, K, latent] -> actions [B, K, action_dim]``.

        The state half of the decoder's first layer is computed once per state, not per sample.
        """
        features = self.decoder.state_features(obs.unsqueeze(0))
        action = self.decoder.from_features(features, z.unsqueeze(0))[0]
        return self.action_box.clip(action) if self.clip_actions else action

    def decode_candidates(self, obs: torch.Tensor, z_t: torch.Tensor) -> torch.Tensor:
        """``decode`` candidate-major: ``obs: [B, obs_dim], z_t: [B, latent, K] -> [B, action_dim, K]``,
        in the element-wise form ``torch.compile`` fuses (one hidden layer only)."""
        features = self.decoder.state_features(obs.unsqueeze(0))
        action = self.decoder.candidates(features, z_t.unsqueeze(0))[0]
        if not self.clip_actions:
            return action
        box = self.action_box
        return torch.maximum(torch.minimum(action, box.high[:, None]), box.low[:, None])

    def sample_latent(self, *shape: int, candidate_major: bool = False) -> torch.Tensor:
        """Prediction-mode noise ``z ~ N(0, 1)`` of shape ``[*shape, latent]`` (paper 3.1.1);
        ``candidate_major`` as in ``ActionBox.sample``."""
        device = self.action_box.low.device
        if candidate_major:
            *lead, k = shape
            z = torch.randn(*lead, self.latent_dim, k, device=device).transpose(-1, -2)
        else:
            z = torch.randn(*shape, self.latent_dim, device=device)
        if self.latent_clip is not None:
            z = z.clamp(-self.latent_clip, self.latent_clip)
        return z

    def loss(
        self, obs: torch.Tensor, action: torch.Tensor, eps: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Eq. 3: ``L = L_recon + kl_weight * L_KL`` with the reparameterised ``z = mu + sigma * eps``.

        Returns ``(loss, recon, kl)``. The decoder output is not clipped here, so that the
        reconstruction gradient never vanishes at the box's edge.
        """
        mu, log_var = self.encode(obs, action)
        z = mu + torch.exp(0.5 * log_var) * eps
        recon_action = self.decoder(obs.unsqueeze(0), z.unsqueeze(0).unsqueeze(2))[0, :, 0]
        recon = (recon_action - action).pow(2).mean()
        kl_terms = -0.5 * (1 + log_var - mu.pow(2) - log_var.exp())
        kl = kl_terms.mean() if self.kl_reduction == "mean" else kl_terms.sum(-1).mean()
        return recon + self.kl_weight * kl, recon, kl
