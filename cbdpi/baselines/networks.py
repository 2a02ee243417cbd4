"""The networks the actor-critic baselines are built from, TorchRL modules sized from the env's specs."""

from __future__ import annotations

import torch
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, NormalParamExtractor, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.modules.models.batchrenorm import BatchRenorm1d


def env_dims(env: EnvBase) -> tuple[int, int]:
    """(observation, action) sizes of one env (batched envs add leading dims)."""
    return env.observation_spec["observation"].shape[-1], env.action_spec_unbatched.shape[-1]


def tanh_gaussian_actor(env: EnvBase, body: nn.Module, scale_lb: float, device) -> ProbabilisticActor:
    """A tanh-squashed Gaussian policy over the env's action box, ``body`` mapping the observation
    to ``2 x dim(A)`` (means, then pre-softplus scales). Samples under ``ExplorationType.RANDOM``;
    the tanh of the mean, scaled to the box, under ``DETERMINISTIC`` (evaluation)."""
    action_spec = env.action_spec_unbatched.to(device)
    net = nn.Sequential(body, NormalParamExtractor(scale_lb=scale_lb))
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        out_keys=["action"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high, "tanh_loc": False},
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=False,
    )


def mlp(in_features: int, out_features: int, hidden, device) -> MLP:
    """ReLU MLP (the baselines' papers and Stable-Baselines3 use ReLU throughout)."""
    return MLP(in_features, out_features, num_cells=list(hidden), activation_class=nn.ReLU, device=device)


def q_network(env: EnvBase, out_features: int, hidden, device) -> ValueOperator:
    """Q(s, a) as a ``ValueOperator`` reading ``observation`` and ``action``; ``out_features``
    values per pair (1, or TQC's quantiles)."""
    obs_dim, action_dim = env_dims(env)
    return ValueOperator(mlp(obs_dim + action_dim, out_features, hidden, device), in_keys=["observation", "action"])


class BatchRenorm(BatchRenorm1d):
    """``torchrl.modules.BatchRenorm1d`` whose warm-up counter stops at ``warmup_steps``.

    The library's layer counts its training passes in ``num_batches_tracked`` and scales the
    renormalisation corrections r and d by ``num_batches_tracked // warmup_steps``, meant to be 0
    during the warm-up and 1 after it; but its clamp of the counter is not in place, so the factor
    grows to 2 at twice the warm-up, 3 at three times, and so on, multiplying the corrections it
    should cap (Ioffe, 2017: r in [1/r_max, r_max], d in [-d_max, d_max]). Clamped here after
    every training pass, the factor stays 1 after the warm-up, as in the reference CrossQ (sbx).
    An unbatched input (one env's observation, as a collector acts) is normalised as a batch of one.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 1:
            return self.forward(x.unsqueeze(0)).squeeze(0)
        out = super().forward(x)
        if self.training and self.warmup_steps > 0:
            # out of place, then copied: an in-place clamp_ has no vmap batching rule (TorchRL's
            # losses vmap the critics), and its fallback warns on every pass
            self.num_batches_tracked.copy_(self.num_batches_tracked.clamp(max=self.warmup_steps))
        return out


def renorm_mlp(in_features: int, out_features: int, hidden, momentum: float, warmup: int, device) -> nn.Sequential:
    """CrossQ's network (Bhatt et al., 2024): batch renormalisation of the input and after each
    hidden layer's activation, then a linear output."""
    layers: list[nn.Module] = [BatchRenorm(in_features, momentum=momentum, warmup_steps=warmup)]
    width = in_features
    for cells in hidden:
        layers += [
            nn.Linear(width, cells),
            nn.ReLU(),
            BatchRenorm(cells, momentum=momentum, warmup_steps=warmup),
        ]
        width = cells
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers).to(device)
