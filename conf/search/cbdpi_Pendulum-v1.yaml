# @package _global_
# The study of conf/search/cbdpi.yaml on Pendulum-v1, at a budget of 5000 frames a seed
# (3 seeds a trial, an evaluation every 500 frames):
#   python train.py -m +search=cbdpi_Pendulum-v1 hydra/launcher=parallel hydra.launcher.n_jobs=2
defaults:
  - cbdpi
  - override /env: Pendulum-v1
collector: {total_frames: 5000}
eval: {interval: 500, episodes: 10}
