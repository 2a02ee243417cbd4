# What the analysis compares runs with and how it reads them, per env: not measured here.
# steps: the table's columns (env steps); verdict: the budgets of the verdict table;
# falls_after: falls are counted in training episodes that ended after this step (the first
# episodes of every algorithm fall while it explores at random); train_crossings: landmarks of the
# smoothed training return (BipedalWalker-v3: -100 no longer falling at once, 0, 100 walks);
# threshold: the evaluation return that counts as solved.
bootstrap_reps: 2000      # rliable's examples use 2000-50000; 2000 keeps a table under a second
train_window: 10          # training episodes per trailing mean (the paper's Figure 1 smooths too)
envs:
  BipedalWalker-v3:
    steps: [10000, 25000, 50000, 100000]
    verdict: [50000, 100000]
    falls_after: 10000
    train_crossings: [-100, 0, 100]
    published:
      # rl-baselines3-zoo's trained agents: one seed each, a deterministic evaluation of 10
      # episodes (DLR-RM/rl-trained-agents */BipedalWalker-v3_1/evaluations.npz)
      source: rl-baselines3-zoo's trained agents (one seed each)
      final: "rl-baselines3-zoo benchmark at 500k steps: SAC 297.7 ± 33.1, TQC 329.8"
      agents:
        tqc (zoo agent): {50000: 239.5, 100000: 324.9, 300000: 332.3, 500000: 293.4}
        sac (zoo agent): {50000: -48.1, 100000: -72.7, 300000: 194.4, 500000: 297.2}
        td3 (zoo agent): {50000: -103.2, 100000: -11.8, 300000: 314.8, 500000: 310.8}
  Pendulum-v1:
    steps: [2000, 5000, 10000, 20000]
    verdict: [5000, 20000]
    threshold: -200.0
  # The held-out check (conf/experiment/heldout.yaml): 5 seeds to 50k, 10 evaluation episodes
  # every 5k. Hopper-v5 terminates when it falls, from its first episodes on; falls count after
  # the longest warm-up of random play (the zoo's TQC and SAC: 10k frames; CBDPI: 1k), so that no
  # algorithm's count holds random episodes. Swimmer-v5 never terminates.
  Hopper-v5:
    steps: [10000, 25000, 50000]
    verdict: [25000, 50000]
    falls_after: 10000
  Swimmer-v5:
    steps: [10000, 25000, 50000]
    verdict: [25000, 50000]
