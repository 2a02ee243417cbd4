"""Atomic checkpoints: written to a temporary file, then renamed over the previous one, so an
interrupted run never leaves a half-written checkpoint behind."""

from __future__ import annotations

import os

import torch

CHECKPOINT_NAME = "checkpoint.pt"


def save_checkpoint(run_dir: str, loss, updater, frames: int) -> str:
    """Save every network (critic ensemble with its Q^A/Q^B role bit, VAE, actor), the optimiser
    states and the counters to ``run_dir/checkpoint.pt``."""
    path = os.path.join(run_dir, CHECKPOINT_NAME)
    tmp = path + ".tmp"
    torch.save(
        {
            "loss": loss.state_dict(),
            "updater": updater.state_dict(),
            "frames": frames,
            "torch_rng": torch.get_rng_state(),
        },
        tmp,
    )
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str, loss, updater) -> int:
    """Restore what ``save_checkpoint`` wrote; returns the frame count."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    loss.load_state_dict(state["loss"])
    updater.load_state_dict(state["updater"])
    return state["frames"]
