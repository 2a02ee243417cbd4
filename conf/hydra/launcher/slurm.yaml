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
signal_delay_s: 120      # SLURM sends USR2 this long before the time limit: time to finish a step and checkpoint
max_num_timeout: 3       # submitit requeues a job that reached its time limit at most this often
# On USR2 (the time limit is near, or a preemption) train.py saves a checkpoint; with resume=auto it then
# hands the signal to submitit, which requeues the job, and the requeued job continues from the checkpoint.
# Without resume=auto the job exits 75: continue it with `python train.py resume=<its run dir>`.
