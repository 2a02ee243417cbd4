# A SLURM preset on top of hydra-submitit-launcher: `python train.py -m hydra/launcher=slurm seed=0,1,2`.
# One job per seed/override, each one Continuous BDPI run; set partition/account for your cluster.
defaults:
  - submitit_slurm

timeout_min: 2880        # 48 h: a 1M-frame BipedalWalker run on a GPU node (see README, "Speed")
cpus_per_task: 4
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
# At the time limit SLURM sends SIGTERM: train.py saves a checkpoint and exits; continue the job
# with `python train.py resume=<its run dir>` (the job's folder under the sweep directory).
