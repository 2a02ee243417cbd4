# @package _global_
# Soft Actor-Critic, the baseline of the paper's comparison (4.2), built from TorchRL's SACLoss
# (cbdpi/baselines/sac.py). Only the sac section (conf/config.yaml) and the buffer apply; the CBDPI
# sections are ignored.
algo: sac
replay_buffer: {capacity: 100_000, batch_size: 256}   # the paper's SAC (4.2)
