# @package _global_
# The study of conf/search/cbdpi.yaml on LunarLanderContinuous-v3, at a budget of 10000 frames a seed
# (3 seeds a trial, an evaluation every 1000 frames):
#   python train.py -m +search=cbdpi_LunarLanderContinuous-v3 hydra/launcher=parallel hydra.launcher.n_jobs=2
defaults:
  - cbdpi
  - override /env: LunarLanderContinuous-v3
collector: {total_frames: 10000}
eval: {interval: 1000, episodes: 5}
