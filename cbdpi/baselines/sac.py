"""Soft Actor-Critic baseline from TorchRL parts, in the shape of TorchRL's sota-implementations/sac.

``make_sac_agent`` builds the tanh-Gaussian actor and the ``SACLoss`` (twin Q critics with
target copies, tuned entropy coefficient); ``SACUpdater`` has the interface of
``cbdpi.algo.updater.CBDPIUpdater`` (``batch_size``, ``sample``, ``update``, ``num_updates``,
``state_dict``) so that train.py's loop drives either agent.

Bootstrapping stops on ``("next", "terminated")`` only (TorchRL's TD(0) estimator reads the
loss's ``terminated`` key): a time-limit truncation still bootstraps from the next state.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, NormalParamExtractor, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from cbdpi.errors import NonFiniteLossError

METRICS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
LOSSES = ("loss_actor", "loss_qvalue", "loss_alpha")


def make_sac_agent(cfg, env: EnvBase, device: torch.device | str = "cpu") -> tuple[ProbabilisticActor, SACLoss]:
    """The acting policy and the ``SACLoss`` around it, sized from the env's specs, on ``device``.

    The actor samples under ``ExplorationType.RANDOM`` (its default) and returns the tanh of the
    Gaussian mean, scaled to the action box, under ``ExplorationType.DETERMINISTIC``. The actor's
    parameters are the loss's ``actor_network_params``: updates show in the acting policy.
    """
    sac = cfg.sac
    action_spec = env.action_spec_unbatched.to(device)  # one env's action (batched envs add dims)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = action_spec.shape[-1]
    hidden = list(sac.hidden)

    actor_net = nn.Sequential(
        MLP(obs_dim, 2 * action_dim, num_cells=hidden, activation_class=nn.ReLU, device=device),
        NormalParamExtractor(scale_lb=sac.scale_lb),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        out_keys=["action"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high, "tanh_loc": False},
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=False,
    )
    qvalue = ValueOperator(
        MLP(obs_dim + action_dim, 1, num_cells=hidden, activation_class=nn.ReLU, device=device),
        in_keys=["observation", "action"],
    )
    target_entropy = sac.target_entropy if sac.target_entropy == "auto" else float(sac.target_entropy)
    # built from on-device modules (as sota-implementations/sac): the loss then shares their parameters
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=sac.num_qvalue_nets,
        loss_function="l2",
        alpha_init=sac.init_alpha,
        target_entropy=target_entropy,
        delay_qvalue=True,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=sac.gamma)
    return actor, loss


class SACUpdater:
    """One SAC gradient step per ``update``: actor, critics and entropy coefficient, each with its
    own Adam (as sota-implementations/sac), then a Polyak step of the target critics.

    The target critics live in ``loss.state_dict()`` (``target_qvalue_network_params``); this
    object's ``state_dict`` holds the optimisers and counters. Restore the loss *after* building
    the updater: ``SoftUpdate`` copies the online critics into the targets when it is created.
    """

    def __init__(self, loss: SACLoss, *, batch_size: int = 256, lr: float = 1e-4, tau: float = 0.005):
        self.loss = loss
        self.batch_size = batch_size
        self.tau = tau
        self.optim_actor = torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=lr)
        self.optim_critic = torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=lr)
        self.optim_alpha = torch.optim.Adam([loss.log_alpha], lr=lr)
        self.optimizers = (self.optim_actor, self.optim_critic, self.optim_alpha)
        self.target_updater = SoftUpdate(loss, tau=tau)
        self._num_updates = 0

    @property
    def num_updates(self) -> int:
        return self._num_updates

    def sample(self, replay_buffer) -> TensorDictBase:
        """One batch of ``batch_size`` transitions."""
        return replay_buffer.sample(self.batch_size)

    def update(self, batch: TensorDictBase) -> TensorDict:
        """One gradient step on ``batch`` (moved to the loss's device); returns the scalar metrics (detached)."""
        loss_td = self.loss(batch.to(self.loss.log_alpha.device))
        self._check_finite(loss_td)
        # actor loss uses detached critic params, the critic target is computed without gradient
        # and the alpha loss uses a detached log-prob: one backward gives each its own gradient
        total = loss_td["loss_actor"] + loss_td["loss_qvalue"] + loss_td["loss_alpha"]
        for optim in self.optimizers:
            optim.zero_grad(set_to_none=True)
        total.backward()
        for optim in self.optimizers:
            optim.step()
        self.target_updater.step()
        self._num_updates += 1
        return TensorDict({key: loss_td[key].detach() for key in METRICS})

    def _check_finite(self, loss_td: TensorDictBase) -> None:
        for key in LOSSES:
            value = loss_td[key]
            if not torch.isfinite(value).all():
                raise NonFiniteLossError(
                    f"{key} became {value.item()} during update {self._num_updates + 1}: "
                    "lower sac.lr or check rewards/observations for NaN"
                )

    def state_dict(self) -> dict:
        return {
            "optim_actor": self.optim_actor.state_dict(),
            "optim_critic": self.optim_critic.state_dict(),
            "optim_alpha": self.optim_alpha.state_dict(),
            "target_updater": self.target_updater.state_dict(),
            "num_updates": self._num_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.optim_actor.load_state_dict(state["optim_actor"])
        self.optim_critic.load_state_dict(state["optim_critic"])
        self.optim_alpha.load_state_dict(state["optim_alpha"])
        self.target_updater.load_state_dict(state["target_updater"])
        self._num_updates = state["num_updates"]


def make_sac_updater(cfg, loss: SACLoss) -> SACUpdater:
    return SACUpdater(loss, batch_size=cfg.replay_buffer.batch_size, lr=cfg.sac.lr, tau=cfg.sac.tau)
