"""TD3 (Fujimoto et al., 2018) from TorchRL's ``TD3Loss``, in the shape of sota-implementations/td3:
a deterministic tanh actor, twin critics with target copies, target policy smoothing, and a
delayed actor: the critics step every update, the actor and every target network every
``td3.policy_delay`` updates. Exploration adds Gaussian noise to the actor's action while the
collector samples (``ExplorationType.RANDOM``); evaluation plays the actor's action itself.

The noise settings are in half-widths of the action box, as Stable-Baselines3 states them in its
[-1, 1]-scaled action space: on BipedalWalker's [-1, 1] box they are the absolute values.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import AdditiveGaussianModule, TanhModule
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from cbdpi.baselines.networks import env_dims, mlp, q_network
from cbdpi.baselines.updater import ActorCriticUpdater, Phase, zero_step


def half_width(env: EnvBase) -> float:
    """Mean half-width of the action box (1 for a [-1, 1] box)."""
    space = env.action_spec_unbatched.space
    return float(((space.high - space.low) / 2).mean())


def make_td3_actor_and_loss(cfg, env: EnvBase, device: torch.device | str = "cpu"):
    """The exploring policy (actor, then Gaussian noise under ``ExplorationType.RANDOM``) and the
    ``TD3Loss``; the loss holds the actor's parameters, so the policy acts with the newest ones."""
    td3 = cfg.td3
    action_spec = env.action_spec_unbatched.to(device)
    obs_dim, action_dim = env_dims(env)
    actor = TensorDictSequential(
        TensorDictModule(mlp(obs_dim, action_dim, td3.hidden, device), in_keys=["observation"], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
    )
    qvalue = q_network(env, 1, td3.hidden, device)
    scale = half_width(env)
    loss = TD3Loss(
        actor,
        qvalue,
        action_spec=action_spec,
        num_qvalue_nets=td3.num_qvalue_nets,
        policy_noise=td3.policy_noise * scale,
        noise_clip=td3.noise_clip * scale,
        loss_function="l2",
        delay_actor=True,
        delay_qvalue=True,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=td3.gamma)
    noise = AdditiveGaussianModule(
        spec=action_spec, sigma_init=1.0, sigma_end=1.0, std=td3.exploration_noise * scale, device=device
    )
    return TensorDictSequential(actor, noise), loss


def make_td3_updater(cfg, loss: TD3Loss) -> ActorCriticUpdater:
    td3 = cfg.td3
    optimizers = {
        "actor": torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=td3.lr),
        "critic": torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=td3.lr),
    }
    target_updater = SoftUpdate(loss, tau=td3.tau)

    def critic_step(batch):
        loss_qvalue, _ = loss.value_loss(batch)
        zero_step([optimizers["critic"]], {"loss_qvalue": loss_qvalue})
        return {"loss_qvalue": loss_qvalue.detach()}

    def actor_step(batch):
        loss_actor, _ = loss.actor_loss(batch)
        zero_step([optimizers["actor"]], {"loss_actor": loss_actor})
        target_updater.step()  # actor and critic targets, on the delayed schedule (TD3's Algorithm 1)
        return {"loss_actor": loss_actor.detach()}

    return ActorCriticUpdater(
        loss,
        [
            Phase("critic", critic_step),
            Phase("actor", actor_step, every=td3.policy_delay),
        ],
        optimizers,
        batch_size=cfg.replay_buffer.batch_size,
        target_updater=target_updater,
        compile=cfg.compile,
        hint="lower td3.lr or check rewards/observations for NaN",
    )
