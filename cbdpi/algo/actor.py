"""The discriminator actor of paper 3.3.2, as a TorchRL policy ``observation -> action``.

``DiscriminatorNetwork`` is pi(s, a) in (0, 1): the probability of accepting action a in state s.
``DiscriminatorActor`` acts by rejection sampling: draw K uniform candidates in the action box,
accept each, in order, with probability pi(s, a), return the first accepted one. An untrained
actor gives every candidate the same probability, so it acts uniformly over the box.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Composite
from torchrl.envs.utils import ExplorationType, exploration_type

from cbdpi.algo.box import ActionBox
from cbdpi.algo.config import OnReject
from cbdpi.algo.stacked import StackedStateInputMLP

# Acting evaluates pi on every (observation, candidate) pair, and the eager network materialises
# [observations, candidates, hidden] activations (three at once): 4 GB per 1000 observations at
# 4096 candidates x 256 hidden units. Observations are evaluated in chunks of at most this many
# (observation x candidate x hidden unit) elements, 32 MB per activation tensor, whatever the batch.
MAX_CHUNK_ELEMENTS = 2**23


class DiscriminatorNetwork(nn.Module):
    """pi(s, a) = sigmoid(MLP([s; a])), first layer factorised (state half once per state).

    The output layer starts at zero, so an untrained pi is exactly 0.5 for every (s, a): the
    actor "starts fully uniform over the whole action space" (3.3.3) by construction rather than
    only approximately, as a randomly initialised last layer would give.
    """

    def __init__(
        self, obs_dim: int, action_dim: int, hidden_sizes: Sequence[int] = (256,), zero_init_output: bool = True
    ):
        super().__init__()
        self.net = StackedStateInputMLP(1, obs_dim, action_dim, hidden_sizes, 1)
        if zero_init_output:
            weight, bias = self.net.output_layer
            with torch.no_grad():
                weight.zero_()
                bias.zero_()

    @property
    def hidden_width(self) -> int:
        """The widest hidden layer: evaluating K actions of B states materialises [B, K, width]."""
        return max([self.net.w_input.shape[-1]] + [w.shape[-1] for w in self.net.rest.weights[:-1]])

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``obs: [B, obs_dim], actions: [B, K, action_dim] -> probabilities [B, K]``."""
        return torch.sigmoid(self.net(obs.unsqueeze(0), actions.unsqueeze(0))[0, ..., 0])


class DiscriminatorActor(TensorDictModuleBase):
    """Rejection-sampling policy over a ``DiscriminatorNetwork`` (paper 3.3.2).

    Exploration type ``RANDOM`` or unset: the first accepted of ``num_candidates`` uniform
    candidates. When none is accepted (the paper is silent), ``on_reject`` decides:
    ``proportional`` (default) draws one candidate with probability proportional to pi, which is
    what continuing the scan over ever more candidates converges to, so the policy stays the
    paper's a ~ pi(a|s); ``best`` takes the candidate with the largest pi; ``uniform`` takes the
    first candidate. ``DETERMINISTIC`` / ``MODE`` / ``MEAN`` / ``MEDIAN``: the candidate with the
    largest pi. Works on any batch shape of observations; large batches are evaluated in chunks
    (``MAX_CHUNK_ELEMENTS``) after every random number is drawn, so the actions do not depend on
    the chunking.
    """

    def __init__(
        self,
        network: DiscriminatorNetwork,
        action_spec,
        num_candidates: int = 4096,
        on_reject: str = "proportional",
        observation_key="observation",
        action_key="action",
    ):
        super().__init__()
        on_reject = OnReject(on_reject).value  # a ValueError naming the allowed values
        if num_candidates < 1:
            raise ValueError(f"actor.num_candidates must be >= 1, got {num_candidates}")
        self.network = network
        self.action_box = ActionBox(action_spec.space.low, action_spec.space.high)
        self.action_shape = action_spec.shape
        self.num_candidates = num_candidates
        self.on_reject = on_reject
        self.in_keys = [observation_key]
        self.out_keys = [action_key]
        self.spec = Composite({action_key: action_spec})

    @torch.no_grad()
    def select(self, obs: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """``obs: [B, obs_dim] -> actions [B, action_dim]``."""
        batch = obs.shape[0]
        candidates = self.action_box.sample(batch, self.num_candidates)
        probs = self._probabilities(obs, candidates)
        if deterministic:
            index = probs.argmax(-1)
        else:
            accepted = torch.rand_like(probs) < probs
            any_accepted = accepted.any(-1)
            # argmax returns the *first* maximal index: the first accepted candidate.
            index = accepted.to(torch.uint8).argmax(-1)
            if not bool(any_accepted.all()):
                index = torch.where(any_accepted, index, self._fallback(probs))
        return candidates[torch.arange(batch, device=obs.device), index]

    def _probabilities(self, obs: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """pi of every candidate, ``chunk`` observations per network call. The network draws no
        random numbers and each observation's row is computed alone, so chunks change nothing."""
        chunk = max(1, MAX_CHUNK_ELEMENTS // (self.num_candidates * self.network.hidden_width))
        if obs.shape[0] <= chunk:
            return self.network(obs, candidates)
        # one output allocated up front: no small allocations outlive a chunk's large temporaries
        # (those would fragment the heap, see cbdpi.machine.tune_malloc)
        probs = obs.new_empty(candidates.shape[:2])
        for i in range(0, obs.shape[0], chunk):
            probs[i : i + chunk] = self.network(obs[i : i + chunk], candidates[i : i + chunk])
        return probs

    def _fallback(self, probs: torch.Tensor) -> torch.Tensor:
        if self.on_reject == "proportional":
            # scaled by the row's largest pi, so that only ratios count however small pi is; a row
            # whose pi all underflowed to 0 has no ratios left and draws uniformly
            peak = probs.amax(-1, keepdim=True)
            weights = torch.where(peak > 0, probs / peak, torch.ones_like(probs))
            return torch.multinomial(weights, 1).squeeze(-1)
        if self.on_reject == "best":
            return probs.argmax(-1)
        return torch.zeros(probs.shape[0], dtype=torch.long, device=probs.device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.in_keys[0])
        batch_shape = obs.shape[:-1]
        mode = exploration_type()
        deterministic = mode not in (None, ExplorationType.RANDOM)
        action = self.select(obs.reshape(-1, obs.shape[-1]).float(), deterministic)
        tensordict.set(self.out_keys[0], action.reshape(*batch_shape, *self.action_shape))
        return tensordict


class VAEActor(TensorDictModuleBase):
    """The ablation of paper 4.3: an actor that samples a conditional VAE trained on the critics'
    greedy actions (Eq. 3 on (s, A*) pairs) instead of the discriminator.

    ``RANDOM`` or unset: decode z ~ N(0, 1); ``DETERMINISTIC`` and the other modes: decode z = 0,
    the prior's mode. Decoded actions are clipped to the box.
    """

    def __init__(self, vae, action_spec, observation_key="observation", action_key="action"):
        super().__init__()
        self.vae = vae
        self.action_shape = action_spec.shape
        self.in_keys = [observation_key]
        self.out_keys = [action_key]
        self.spec = Composite({action_key: action_spec})

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.in_keys[0])
        batch_shape = obs.shape[:-1]
        flat = obs.reshape(-1, obs.shape[-1]).float()
        z = torch.randn(flat.shape[0], 1, self.vae.latent_dim, device=flat.device)
        if exploration_type() not in (None, ExplorationType.RANDOM):
            z = torch.zeros_like(z)
        action = self.vae.action_box.clip(self.vae.decode(flat, z)[:, 0])
        tensordict.set(self.out_keys[0], action.reshape(*batch_shape, *self.action_shape))
        return tensordict
