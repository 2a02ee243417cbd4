"""Truncated Quantile Critics (Kuznetsov et al., 2020) from TorchRL's ``TQCLoss``: SAC's actor and
schedule, critics that predict ``tqc.num_quantiles`` return quantiles each, and Bellman targets
that pool every target critic's quantiles and drop the ``tqc.drop_per_net x num_qvalue_nets``
highest (the overestimation control). The actor maximises the mean of all quantiles."""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase
from torchrl.objectives import TQCLoss

from cbdpi.baselines.sac import make_sac_actor_and_loss, make_sac_updater


def make_tqc_actor_and_loss(cfg, env: EnvBase, device: torch.device | str = "cpu"):
    tqc = cfg.tqc
    return make_sac_actor_and_loss(
        cfg,
        env,
        device,
        loss_class=TQCLoss,
        out_features=tqc.num_quantiles,
        top_quantiles_to_drop_per_net=tqc.drop_per_net,
    )


def make_tqc_updater(cfg, loss: TQCLoss):
    return make_sac_updater(cfg, loss)
