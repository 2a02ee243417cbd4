"""Fits: several Adam steps of one loss on fixed data (Algorithm 1's "several gradient steps").

``OptimizerFit`` is the plain PyTorch loop (``torch.optim.Adam``, fused), used when
``compile=false``. ``AdamFit`` is the compiled fast path.

Algorithm 1 fits every network "for several gradient steps" on a batch whose targets are fixed
before the first step: 10 critic steps, 10 actor steps for each of the 16 critics in turn, and
the VAE's steps, every env step. Each ``loss.backward(); optimizer.step()`` pays the framework's
fixed overhead whatever the batch, so the actor's 160 small sequential steps dominated the update.
``AdamFit`` makes one step (forward, ``torch.func.grad``, Adam's update) one function that
``torch.compile`` turns into a few fused kernels, with no autograd graph at run time, writing the
new parameters and moments in place. Adam's update in it is the library's own functional form
(``torch.optim.adam.adam``, what ``torch.optim.Adam.step`` calls), so the maths are torch's; the
fusion with the gradient is what is ours, and docs/implementation.md has the measurement that
keeps it (``benchmarks/adam_fit.py``: a compiled ``torch.optim.Adam`` step against it).
Both fits save and load ``torch.optim.Adam``'s state format, so a run can resume with
``compile`` changed; ``tests/test_reference.py`` checks them step for step against
``torch.optim.Adam``.

``autocast``: a dtype (``torch.bfloat16``) to compute the loss and its gradient in under
``torch.autocast`` (matmuls in that dtype, accumulating in fp32); parameters, gradients as Adam
sees them, and the moments stay fp32 (``precision``, docs/performance.md).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import torch
from torch import nn
from torch.func import functional_call, grad_and_value
from torch.optim.adam import adam as functional_adam


def _autocast(device: torch.device, dtype: torch.dtype | None):
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)


class OptimizerFit:
    """``steps`` iterations of ``loss_fn(module, *data).backward(); Adam.step()``."""

    def __init__(self, module: nn.Module, loss_fn: Callable, lr: float, autocast: torch.dtype | None = None):
        self.module = module
        self.loss_fn = loss_fn
        self.autocast = autocast
        self.optim = torch.optim.Adam(module.parameters(), lr=lr, fused=True)

    def __call__(self, *data, steps: int) -> torch.Tensor:
        loss = torch.full((), float("nan"))
        device = next(self.module.parameters()).device
        for _ in range(steps):
            with _autocast(device, self.autocast):
                loss = self.loss_fn(self.module, *data).float()
            self.optim.zero_grad(set_to_none=True)
            loss.backward()
            self.optim.step()
        return loss.detach()

    def state_dict(self) -> dict:
        return self.optim.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.optim.load_state_dict(state)


def make_fit(module: nn.Module, loss_fn: Callable, lr: float, compile: bool, autocast: torch.dtype | None = None):
    """The compiled ``AdamFit`` or the eager ``OptimizerFit`` (same maths, tested equal)."""
    if compile:
        return AdamFit(module, loss_fn, lr, compile=True, autocast=autocast)
    return OptimizerFit(module, loss_fn, lr, autocast=autocast)


class AdamFit:
    """Adam on the parameters of ``module`` for ``loss_fn(module, *data)``.

    ``__call__(*data, steps)`` performs ``steps`` Adam steps on the same ``data`` and returns the
    loss of the last step (before its update), as the last ``loss.backward()`` would see it.
    Parameters are updated in place; the Adam state lives in ``state_dict()``.
    """

    def __init__(
        self,
        module: nn.Module,
        loss_fn: Callable,
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        compile: bool = False,
        autocast: torch.dtype | None = None,
    ):
        self.module = module
        self.names = [name for name, _ in module.named_parameters()]
        self.params = [p for _, p in module.named_parameters()]
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        # one step counter per parameter, as torch.optim.Adam keeps them (its state format)
        self.steps = [torch.zeros((), dtype=torch.float32, device=self._step_device(p)) for p in self.params]
        # torch.optim.Adam's hyper-parameter record, for state_dict() in its format
        self._param_groups = torch.optim.Adam(self.params, lr=lr, betas=betas, eps=eps).state_dict()["param_groups"]
        wrapper = _LossOf(module, loss_fn)
        device = self.params[0].device
        self._capturable = device.type == "cuda"  # steps on the GPU: no host sync per step

        def loss_of(params, *data):
            with _autocast(device, autocast):
                loss = functional_call(wrapper, {f"net.{n}": p for n, p in zip(self.names, params)}, data)
            return loss.float()

        self._grad_and_loss = grad_and_value(loss_of)
        # one gradient step per compiled call (an unrolled loop of ``steps`` compiles far longer
        # and runs no faster: docs/implementation.md)
        self._step = torch.compile(self._adam_step, dynamic=False) if compile else self._adam_step

    @staticmethod
    def _step_device(param: torch.Tensor) -> torch.device:
        return param.device if param.device.type == "cuda" else torch.device("cpu")

    def _adam_step(self, params, exp_avg, exp_avg_sq, steps, *data):
        grads, loss = self._grad_and_loss(params, *data)
        beta1, beta2 = self.betas
        # the library's Adam (torch.optim.Adam's own update, bias correction included), traced
        # into the same graph as the gradient; it increments each step counter in place
        functional_adam(
            params, list(grads), exp_avg, exp_avg_sq, [], steps, foreach=False, capturable=self._capturable,
            amsgrad=False, beta1=beta1, beta2=beta2, lr=self.lr, weight_decay=0.0, eps=self.eps, maximize=False,
        )  # fmt: skip
        return loss

    @torch.no_grad()
    def __call__(self, *data, steps: int) -> torch.Tensor:
        loss = torch.full((), float("nan"))
        params = [p.detach() for p in self.params]  # aliases: the step writes the parameters
        for _ in range(steps):
            loss = self._step(params, self.exp_avg, self.exp_avg_sq, self.steps, *data)
        return loss

    def state_dict(self) -> dict:
        """``torch.optim.Adam``'s format (a compiled run's state loads into an eager one), holding
        references to the moments as ``torch.optim.Optimizer.state_dict`` does: copy to keep."""
        state = {
            i: {"step": step, "exp_avg": m, "exp_avg_sq": v}
            for i, (step, m, v) in enumerate(zip(self.steps, self.exp_avg, self.exp_avg_sq, strict=True))
        }
        return {"state": state, "param_groups": self._param_groups}

    def load_state_dict(self, state: dict) -> None:
        if state["state"]:
            entries = [state["state"][i] for i in range(len(self.params))]
        else:  # a fit that never stepped
            entries = [
                {"step": torch.zeros(()), "exp_avg": torch.zeros_like(m), "exp_avg_sq": torch.zeros_like(m)}
                for m in self.exp_avg
            ]
        for step, buf, sq, entry in zip(self.steps, self.exp_avg, self.exp_avg_sq, entries, strict=True):
            step.copy_(torch.as_tensor(entry["step"]).reshape(()))
            buf.copy_(entry["exp_avg"])
            sq.copy_(entry["exp_avg_sq"])


class _LossOf(nn.Module):
    """``forward(*data) = loss_fn(net, *data)``: lets ``functional_call`` swap ``net``'s parameters
    for any method ``loss_fn`` calls on it (``forward``, ``loss``...)."""

    def __init__(self, net: nn.Module, loss_fn: Callable):
        super().__init__()
        self.net = net
        self.loss_fn = loss_fn

    def forward(self, *data):
        return self.loss_fn(self.net, *data)
