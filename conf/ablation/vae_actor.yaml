# @package _global_
# 4.3's ablation: a conditional VAE actor fit on the greedy actions instead of the discriminator
actor: {kind: vae}
