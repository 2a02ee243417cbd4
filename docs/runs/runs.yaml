# What the exported runs' own files do not say, by folder (relative to this file): the label the
# analysis shows them under (runs from before the `label` setting), the commit of runs that
# recorded none (taken from docs/experiments.md), and the CPU they ran on. Every run here ran
# with threads=1 on a 2-core VM beside one to three other runs (docs/experiments.md), so its
# wall time is that of a shared core.
folders:
  BipedalWalker-v3/cbdpi_critics_16: {label: CBDPI-16, commit: a8dd596, cpu: "Xeon with AMX, shared"}
  BipedalWalker-v3/cbdpi_critics_4_replay_buffer.batch_size_256: {label: CBDPI-4, cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/cbdpi_tuned: {label: CBDPI (Pendulum-tuned), cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/crossq: {label: CrossQ, cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/sac: {label: "SAC (paper, a8dd596)", commit: a8dd596, cpu: "Xeon with AMX, shared (seeds 3-4: the slower machine after it)"}
  BipedalWalker-v3/sac_2bbee35: {label: SAC (paper), cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/sac_zoo: {label: SAC (zoo), cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/td3: {label: TD3, cpu: "AMD EPYC, shared"}
  BipedalWalker-v3/tqc: {label: TQC, cpu: "AMD EPYC, shared"}
  Pendulum-v1/cbdpi: {label: CBDPI (env file), cpu: "AMD EPYC, shared"}
  Pendulum-v1/cbdpi_tuned: {label: CBDPI (tuned), cpu: "AMD EPYC, shared"}
  Pendulum-v1/crossq: {label: CrossQ, cpu: "AMD EPYC, shared"}
  Pendulum-v1/sac: {label: SAC (paper), cpu: "AMD EPYC, shared"}
  Pendulum-v1/sac_zoo: {label: SAC (zoo), cpu: "AMD EPYC, shared"}
  Pendulum-v1/td3: {label: TD3, cpu: "AMD EPYC, shared"}
  Pendulum-v1/tqc: {label: TQC, cpu: "AMD EPYC, shared"}
  # the held-out check (conf/experiment/heldout.yaml, heldout_bipedal.yaml), exported as
  # heldout/<env>/<algo>/<seed> and heldout_bipedal/BipedalWalker-v3/cbdpi_rule/<seed>
  heldout/Hopper-v5/tqc: {label: TQC, cpu: "AMD EPYC, shared"}
  heldout/Hopper-v5/sac_zoo: {label: SAC (zoo), cpu: "AMD EPYC, shared"}
  heldout/Hopper-v5/cbdpi: {label: CBDPI (rule), cpu: "AMD EPYC, shared"}
  heldout/Swimmer-v5/tqc: {label: TQC, cpu: "AMD EPYC, shared"}
  heldout/Swimmer-v5/sac_zoo: {label: SAC (zoo), cpu: "AMD EPYC, shared"}
  heldout/Swimmer-v5/cbdpi: {label: CBDPI (rule), cpu: "AMD EPYC, shared"}
  heldout_bipedal/BipedalWalker-v3/cbdpi_rule: {label: CBDPI (rule), cpu: "AMD EPYC, shared"}

# The report of these runs (docs/peers.md): per env, the labels whose probability of improvement
# on every other label is shown (references), and the figures, at most six labels each (the first
# is docs/peers_<env>.png, the others docs/peers_<env>_<name>.png).
report:
  BipedalWalker-v3:
    references: [CBDPI-4, CBDPI-16]
    figures:
      - {labels: [TQC, SAC (zoo), CrossQ, TD3, SAC (paper), CBDPI-4]}
      - {name: cbdpi, labels: [CBDPI-4, CBDPI-16, CBDPI (Pendulum-tuned), SAC (paper), "SAC (paper, a8dd596)"]}
  Pendulum-v1:
    references: [CBDPI (tuned), CBDPI (env file)]
    figures:
      - {labels: [TQC, SAC (zoo), CrossQ, TD3, SAC (paper), CBDPI (tuned)]}
      - {name: cbdpi, labels: [CBDPI (tuned), CBDPI (env file), SAC (zoo), SAC (paper)]}
