"""The critic ensemble: ``Nc`` critics, each with its own Q^A and Q^B (paper 3.1, 3.1.2, 3.2.2).

Storage: two *slots*, each one ``StackedQNetwork`` holding one Q-network per critic as stacked
parameters (leading dimension ``Nc``). Which slot plays Q^A is a single bit, ``a_slot``: every
critic swaps Q^A and Q^B at every training iteration (Algorithm 1), so the roles of all critics
flip together and a swap is a bit flip, not a copy of weights. Only the Q^A slot receives
gradients; Q^B's parameters keep ``grad=None``, so the shared Adam skips them exactly as a
separate, idle optimiser of Q^B would.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from cbdpi.algo.stacked import StackedMLP, StackedStateInputMLP


class StackedQNetwork(nn.Module):
    """``Nc`` Q-networks, evaluated for ``K`` actions per state with state-only work done once.

    Dueling (paper 3.2.2): ``Q(s, a) = V(s) - rho * sigmoid(Ã(s, a))``, where V and Ã are two
    networks that share no weights. Then ``V(s) - rho <= Q(s, a) <= V(s)``: rho is the largest
    possible difference between the Q-values of two actions in one state.
    Without dueling (the paper's ablation, 4.3): a plain MLP on ``[s; a]``.
    """

    def __init__(
        self,
        num_critics: int,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        rho: float,
        dueling: bool = True,
    ):
        super().__init__()
        self.dueling = dueling
        self.rho = float(rho)
        self.advantage = StackedStateInputMLP(num_critics, obs_dim, action_dim, hidden_sizes, 1)
        self.value = StackedMLP(num_critics, obs_dim, hidden_sizes, 1) if dueling else None

    def state_features(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """State-only parts, once per state: the first-layer state half of Ã, and V(s)."""
        features = self.advantage.state_features(obs)
        value = self.value(obs).squeeze(-1) if self.dueling else None
        return features, value

    def from_features(self, features: torch.Tensor, value: torch.Tensor | None, actions: torch.Tensor) -> torch.Tensor:
        """``actions: [Nc, B, K, action_dim] -> Q: [Nc, B, K]``."""
        return self._q(value, self.advantage.from_features(features, actions).squeeze(-1))

    def _q(self, value: torch.Tensor | None, out: torch.Tensor) -> torch.Tensor:
        """Q from the advantage network's output: ``V(s) - rho sigmoid(Ã)`` (3.2.2), or ``out``."""
        return value.unsqueeze(-1) - self.rho * torch.sigmoid(out) if self.dueling else out

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``obs: [Nc, B, obs_dim]``, ``actions: [Nc, B, K, action_dim]`` -> ``[Nc, B, K]``."""
        return self.from_features(*self.state_features(obs), actions)

    def candidates(self, obs: torch.Tensor, actions_t: torch.Tensor) -> torch.Tensor:
        """``forward`` on candidate-major actions ``[Nc, B, action_dim, K]`` -> ``[Nc, B, K]``, in
        the element-wise form ``torch.compile`` fuses (``stacked.candidate_outputs``)."""
        features, value = self.state_features(obs)
        return self._q(value, self.advantage.candidates(features, actions_t)[:, :, 0])


class CriticEnsemble(nn.Module):
    """Q^A and Q^B of ``Nc`` critics: two ``StackedQNetwork`` slots and the role bit."""

    def __init__(
        self,
        num_critics: int,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: Sequence[int],
        rho: float,
        dueling: bool = True,
    ):
        super().__init__()
        self.num_critics = num_critics
        self.slots = nn.ModuleList(
            StackedQNetwork(num_critics, obs_dim, action_dim, hidden_sizes, rho, dueling) for _ in range(2)
        )
        # 0 or 1: the slot that currently plays Q^A. A buffer so that it is checkpointed.
        self.register_buffer("a_slot", torch.zeros((), dtype=torch.long))

    @property
    def q_a(self) -> StackedQNetwork:
        return self.slots[int(self.a_slot)]

    @property
    def q_b(self) -> StackedQNetwork:
        return self.slots[1 - int(self.a_slot)]

    def swap(self) -> None:
        """Swap the roles of Q^A and Q^B for every critic (Algorithm 1, 'Swap Q^A,i and Q^B,i')."""
        self.a_slot.fill_(1 - int(self.a_slot))
