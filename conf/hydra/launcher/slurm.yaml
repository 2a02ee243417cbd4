# A SLURM preset on top of hydra-submitit-launcher: `python train.py -m hydra/launcher=slurm seed=0,1,2`.
# One job per seed/override, each one Continuous BDPI run; set partition/account for your cluster.
defaults:
  - submitit_slurm

timeout_min: 2880        # 48 h, a cluster's usual maximum; how long a run needs on a GPU is not measured here
cpus_per_task: 4
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
# Ahead of the time limit SLURM sends USR2 (SIGTERM at it): train.py saves a checkpoint and exits 75;
# continue the job with `python train.py resume=<its run dir>` (its folder under the sweep directory).
