# @package _global_
# The study of conf/search/cbdpi.yaml on InvertedPendulum-v5, at a budget of 5000 frames a seed
# (3 seeds a trial, an evaluation every 1000 frames):
#   python train.py -m +search=cbdpi_InvertedPendulum-v5 hydra/launcher=parallel hydra.launcher.n_jobs=2
defaults:
  - cbdpi
  - override /env: InvertedPendulum-v5
collector: {total_frames: 5000}
eval: {interval: 1000, episodes: 5}
