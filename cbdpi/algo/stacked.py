"""Stacked (ensemble) MLPs whose first layer is split into a state half and an input half.

Every network of Continuous BDPI takes a state plus a second input (an action for the critics and
the actor, a latent code for the VAE decoder) and is queried with *many* second inputs per state:
200 uniform actions per state for the greedy step (paper 3.3), 50 decoder samples per state for
V(s') (Eq. 4), 4096 candidates per state when acting (3.3.2). A concatenating first layer
``W [s; x] + b`` equals ``W_s s + W_x x + b``, so the state half ``W_s s + b`` is computed once per
state and only ``W_x x`` once per (state, candidate) pair. That factorisation, not the stacking, is
where most of the speed comes from (see ``benchmarks/update_step.py``).

All parameters carry a leading ensemble dimension ``E`` (the ``Nc`` critics, or 1 for the shared
VAE and the actor), so one batched matmul evaluates every member at once and one optimiser updates
them all. Adam is element-wise, so training stacked members is exactly training separate ones.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence

import torch
from torch import nn


def _uniform_(tensor: torch.Tensor, fan_in: int) -> torch.Tensor:
    # Same distribution as torch.nn.Linear's default init, drawn independently for each member so
    # that the critics differ from each other at initialisation (bootstrapping needs diversity).
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        return tensor.uniform_(-bound, bound)


class StackedMLP(nn.Module):
    """``E`` independent MLPs ``in_dim -> hidden... -> out_dim`` with ReLU, linear output.

    ``forward(x)`` takes ``x`` of shape ``[E, B, in_dim]`` and returns ``[E, B, out_dim]``.
    """

    def __init__(self, num_members: int, in_dim: int, hidden_sizes: Sequence[int], out_dim: int):
        super().__init__()
        sizes = [in_dim, *hidden_sizes, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            self.weights.append(nn.Parameter(_uniform_(torch.empty(num_members, fan_in, fan_out), fan_in)))
            self.biases.append(nn.Parameter(_uniform_(torch.empty(num_members, 1, fan_out), fan_in)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            if i < last:
                x = torch.relu(torch.baddbmm(b, x, w))
                continue
            # The output layer in fp32 even under bf16 autocast: a Q-value or probability rounded
            # to bf16's 8 bits would carry a rounding error as large as the TD residual it is fit
            # on (|Q| ~ rho, residuals ~ rho / 50), while the hidden layers' rounding averages out
            # over the output's sum.
            with _without_autocast(x):
                x = torch.baddbmm(b, x.float(), w)
        return x


class StackedStateInputMLP(nn.Module):
    """``E`` independent MLPs on the concatenation ``[state; x]``, first layer factorised.

    ``state_features(s)`` computes the state half of the first layer once per state
    (``[E, B, state_dim] -> [E, B, H1]``); ``from_features(h, x)`` finishes the network for ``K``
    second inputs per state (``x: [E, B, K, x_dim] -> [E, B, K, out_dim]``).
    ``forward(s, x)`` does both.
    """

    def __init__(
        self,
        num_members: int,
        state_dim: int,
        input_dim: int,
        hidden_sizes: Sequence[int],
        out_dim: int,
    ):
        super().__init__()
        if len(hidden_sizes) < 1:
            raise ValueError("a state-input MLP needs at least one hidden layer")
        h1 = hidden_sizes[0]
        fan_in = state_dim + input_dim  # the fan-in of the concatenating layer this one replaces
        self.w_state = nn.Parameter(_uniform_(torch.empty(num_members, state_dim, h1), fan_in))
        self.w_input = nn.Parameter(_uniform_(torch.empty(num_members, input_dim, h1), fan_in))
        self.b_first = nn.Parameter(_uniform_(torch.empty(num_members, 1, h1), fan_in))
        self.rest = StackedMLP(num_members, h1, hidden_sizes[1:], out_dim)
        self.single_hidden_layer = len(hidden_sizes) == 1
        self.out_dim = out_dim

    @property
    def output_layer(self) -> tuple[nn.Parameter, nn.Parameter]:
        return self.rest.weights[-1], self.rest.biases[-1]

    def state_features(self, state: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.b_first, state, self.w_state)

    def from_features(self, features: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        e, b, k, d = x.shape
        if self.single_hidden_layer and self.out_dim == 1 and _fuse_elementwise(x):
            w, bias = self.output_layer
            return fused_output_column(features, x, self.w_input, w[..., 0]).unsqueeze(-1) + bias.view(e, 1, 1, 1)
        pre = torch.bmm(x.reshape(e, b * k, d), self.w_input).view(e, b, k, -1)
        hidden = torch.relu(pre + features.unsqueeze(2))
        return self.rest(hidden.reshape(e, b * k, -1)).view(e, b, k, -1)

    def forward(self, state: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.from_features(self.state_features(state), x)

    def candidates(self, features: torch.Tensor, x_t: torch.Tensor) -> torch.Tensor:
        """``from_features`` for many second inputs per state, candidate-major
        (``x_t: [E, B, D, K] -> [E, B, out_dim, K]``), in the form ``torch.compile`` fuses
        (``candidate_outputs``); one hidden layer only."""
        if not self.single_hidden_layer:
            raise ValueError("candidate-major evaluation needs a one-hidden-layer network")
        w, bias = self.output_layer
        return candidate_outputs(features, x_t, self.w_input, w, bias)


def _without_autocast(x: torch.Tensor):
    device = x.device.type
    if device in ("cpu", "cuda") and torch.is_autocast_enabled(device):
        return torch.autocast(device, enabled=False)
    return contextlib.nullcontext()


def _fuse_elementwise(x: torch.Tensor) -> bool:
    # Under torch.compile in fp32, the element-wise form of a one-output network (below) beats
    # the matmuls in the training fits as well; under bf16 autocast the matmuls win, since they
    # then run on the bf16 units (docs/performance.md).
    device = x.device.type
    return torch.compiler.is_compiling() and not (device in ("cpu", "cuda") and torch.is_autocast_enabled(device))


def fused_output_column(
    features: torch.Tensor, x: torch.Tensor, w_input: torch.Tensor, w_out: torch.Tensor
) -> torch.Tensor:
    """One output column of a one-hidden-layer ``StackedStateInputMLP``, without its bias.

    ``features: [E, B, H]``, ``x: [E, B, K, D]``, ``w_input: [E, D, H]``, ``w_out: [E, H]`` ->
    ``[E, B, K]``. Written element-wise so that, under ``torch.compile``, the first layer, ReLU
    and the output dot product become one fused loop whose ``[E, B, K, H]`` activations are never
    materialised (the training fits' few actions per state; ``candidate_outputs`` is the form for
    many candidates).
    """
    e = x.shape[0]
    pre = features.unsqueeze(2)
    for j in range(x.shape[-1]):
        pre = pre + x[..., j, None] * w_input[:, j].view(e, 1, 1, -1)
    return (torch.relu(pre) * w_out.view(e, 1, 1, -1)).sum(-1)


def candidate_outputs(
    features: torch.Tensor, x_t: torch.Tensor, w_input: torch.Tensor, w_out: torch.Tensor, b_out: torch.Tensor
) -> torch.Tensor:
    """Every output of a one-hidden-layer ``StackedStateInputMLP`` for ``K`` second inputs per
    state, candidate-major: ``features: [E, B, H]`` (the state half, first bias included),
    ``x_t: [E, B, D, K]``, ``w_input: [E, D, H]``, ``w_out: [E, H, O]``, ``b_out: [E, 1, O]`` ->
    ``[E, B, O, K]``.

    Written element-wise with the candidates last so that, under ``torch.compile``, the first
    layer, the ReLU and the output dot products become one loop vectorised across candidates: the
    ``[E, B, K, H]`` activations are never materialised and the sum over hidden units is a plain
    vector accumulation, not a horizontal reduction per candidate (docs/performance.md has the
    measurements, and why a bf16 matmul form is slower here).
    """
    e = x_t.shape[0]
    pre = features.unsqueeze(-1)
    for j in range(x_t.shape[2]):
        pre = pre + x_t[:, :, j, None, :] * w_input[:, j].view(e, 1, -1, 1)
    hidden = torch.relu(pre)
    outputs = [(hidden * w_out[:, :, o].view(e, 1, -1, 1)).sum(2) for o in range(w_out.shape[-1])]
    return torch.stack(outputs, dim=2) + b_out.view(e, 1, -1, 1)
