"""The two fits (compiled ``AdamFit``, eager ``OptimizerFit``) take the same Adam steps and share
``torch.optim.Adam``'s state format, so a run resumes with ``compile`` changed."""

import copy

import pytest
import torch

from cbdpi.algo.actor import DiscriminatorNetwork
from cbdpi.algo.fit import AdamFit, OptimizerFit
from cbdpi.algo.loss import actor_mse


def _data():
    return torch.randn(16, 3), torch.rand(16, 2, 2) * 2 - 1, torch.rand(16, 2)


def _net():
    torch.manual_seed(1)
    return DiscriminatorNetwork(3, 2, [8], zero_init_output=False)


def _assert_same_parameters(a, b):
    for (name, p), q in zip(a.named_parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, atol=1e-6, rtol=1e-5, msg=name)


def test_adam_fit_takes_torch_optim_adams_steps():
    data = _data()
    a, b = _net(), _net()
    AdamFit(a, actor_mse, lr=1e-2)(*data, steps=5)
    OptimizerFit(b, actor_mse, lr=1e-2)(*data, steps=5)
    _assert_same_parameters(a, b)
    assert not torch.equal(a.net.w_state, _net().net.w_state)


@pytest.mark.parametrize("first, second", [(AdamFit, OptimizerFit), (OptimizerFit, AdamFit)])
def test_state_saved_by_one_fit_continues_in_the_other(first, second):
    data = _data()
    straight, resumed = _net(), _net()
    first(straight, actor_mse, lr=1e-2)(*data, steps=6)
    fit = first(resumed, actor_mse, lr=1e-2)
    fit(*data, steps=3)
    state = copy.deepcopy(fit.state_dict())
    assert set(state) == {"state", "param_groups"}  # torch.optim.Adam's format
    other = second(resumed, actor_mse, lr=1e-2)
    other.load_state_dict(state)
    other(*data, steps=3)
    _assert_same_parameters(resumed, straight)
