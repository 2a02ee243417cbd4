"""TorchRL conventions of CBDPILoss: forward on a tensordict, set_keys renames."""

import pytest
import torch
from tensordict import TensorDict

from conftest import make_loss


def _batch(keys=("observation", "action", "reward", "terminated"), shape=(3, 8)):
    obs, act, rew, term = keys
    return TensorDict(
        {
            obs: torch.randn(*shape, 5),
            act: torch.rand(*shape, 2),
            "next": {
                obs: torch.randn(*shape, 5),
                rew: torch.randn(*shape, 1),
                term: torch.zeros(*shape, 1, dtype=torch.bool),
            },
        },
        list(shape),
    )


def test_forward_returns_finite_loss_terms_with_gradients():
    loss = make_loss()
    out = loss(_batch())
    for key in ("loss_vae", "loss_critic", "loss_actor"):
        assert torch.isfinite(out[key]) and out[key].requires_grad
    sum(out[k] for k in ("loss_vae", "loss_critic", "loss_actor")).backward()
    assert loss.critics.q_a.advantage.w_state.grad is not None
    assert loss.critics.q_b.advantage.w_state.grad is None  # Q^B is never fitted


def test_set_keys_renames():
    loss = make_loss()
    loss.set_keys(observation="obs", action="act", reward="rew", terminated="term")
    assert set(map(str, loss.in_keys)) == {
        "obs",
        "act",
        str(("next", "obs")),
        str(("next", "rew")),
        str(("next", "term")),
    }
    out = loss(_batch(("obs", "act", "rew", "term")))
    assert torch.isfinite(out["loss_critic"])
    with pytest.raises(KeyError):
        loss(_batch())  # the default names are gone
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(value="v")


def test_a_batch_shared_by_all_critics_is_accepted():
    out = make_loss(num_critics=4)(_batch(shape=(8,)))
    assert torch.isfinite(out["loss_critic"])


def test_a_nan_loss_stops_with_a_message_naming_the_term_and_update():
    from cbdpi.algo.updater import CBDPIUpdater
    from cbdpi.errors import NonFiniteLossError

    loss = make_loss()
    batch = _batch()
    batch["next", "reward"][0, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match=r"loss_critic became nan during update 1"):
        CBDPIUpdater(loss, batch_size=8).update(batch)
