"""The gradient-step schedule the actor-critic baselines share (SAC, TQC, TD3, CrossQ).

An ``ActorCriticUpdater`` runs one gradient step per ``update(batch)``: each of its ``Phase``s
(a critic step, an actor step, a Polyak step of the target networks) runs on the updates where
``num_updates % every == 0``, in order, on the same batch, as TorchRL's sota-implementations and
Stable-Baselines3 schedule TD3's and CrossQ's delayed policy updates. It has the interface of
``cbdpi.algo.updater.CBDPIUpdater`` (``batch_size``, ``sample``, ``update``, ``num_updates``,
``state_dict``), so the run's loop drives every algorithm alike.

Each phase's step (losses, finite check, backward, optimiser steps) can be compiled with
``torch.compile``, as the sota-implementations compile theirs.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase

from cbdpi.errors import NON_FINITE_HINT, NonFiniteLossError, check_finite


@dataclass
class Phase:
    """``step(batch) -> {name: detached scalar}``, run every ``every`` updates; ``modes``: a
    context manager entered around the (compiled) step, e.g. to set the networks' train/eval
    modes, which a compiled graph assumes fixed."""

    name: str
    step: Callable[[TensorDictBase], dict]
    every: int = 1
    modes: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext


class ActorCriticUpdater:
    """``phases`` in order each update; ``optimizers`` and ``target_updater`` are what
    ``state_dict`` saves (the networks and their target copies live in the loss's state dict).
    Restore the loss *after* building this: a ``SoftUpdate`` copies the online networks into the
    targets when it is created."""

    def __init__(
        self,
        loss: torch.nn.Module,
        phases: list[Phase],
        optimizers: dict[str, torch.optim.Optimizer],
        *,
        batch_size: int,
        target_updater=None,
        compile: bool = False,
        hint: str = NON_FINITE_HINT,
    ):
        self.loss = loss
        self.batch_size = batch_size
        self.optimizers = optimizers
        self.target_updater = target_updater
        self.hint = hint
        self.compiled = compile
        self.phases = [
            Phase(p.name, torch.compile(p.step, dynamic=False) if compile else p.step, p.every, p.modes) for p in phases
        ]
        self.device = next(loss.parameters()).device
        self._num_updates = 0
        self._metrics: dict[str, torch.Tensor] = {}

    @property
    def num_updates(self) -> int:
        return self._num_updates

    def sample(self, replay_buffer) -> TensorDictBase:
        """One batch of ``batch_size`` transitions."""
        return replay_buffer.sample(self.batch_size)

    def update(self, batch: TensorDictBase) -> TensorDict:
        """One gradient step on ``batch`` (moved to the loss's device); the newest value of every
        metric (a delayed phase's from the last update that ran it)."""
        batch = batch.to(self.device)
        for phase in self.phases:
            if self._num_updates % phase.every == 0:
                with phase.modes():
                    try:
                        metrics = phase.step(batch)
                    except NonFiniteLossError as err:
                        raise NonFiniteLossError(f"{err} during update {self._num_updates + 1}: {self.hint}") from None
                self._metrics.update(metrics)
        self._num_updates += 1
        return TensorDict({k: v.detach().clone() for k, v in self._metrics.items()})

    def state_dict(self) -> dict:
        state = {f"optim_{name}": optim.state_dict() for name, optim in self.optimizers.items()}
        if self.target_updater is not None:
            state["target_updater"] = self.target_updater.state_dict()
        return {**state, "num_updates": self._num_updates}

    def load_state_dict(self, state: dict) -> None:
        for name, optim in self.optimizers.items():
            optim.load_state_dict(state[f"optim_{name}"])
        if self.target_updater is not None:
            self.target_updater.load_state_dict(state["target_updater"])
        self._num_updates = state["num_updates"]


def zero_step(optimizers, losses: dict) -> None:
    """Check ``losses`` (name: scalar), then backward of their sum and one step of each of
    ``optimizers`` (gradients cleared first). The check comes between the losses and the
    optimiser steps, so a NaN never reaches the parameters (compiled, the step is two graphs,
    split at it); the update adds which update it was."""
    check_finite(losses.items())
    total = sum(losses.values())
    for optim in optimizers:
        optim.zero_grad(set_to_none=True)
    total.backward()
    for optim in optimizers:
        optim.step()
