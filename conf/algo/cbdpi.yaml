# @package _global_
# Continuous BDPI (the default agent): its settings are the top-level sections of config.yaml.
algo: cbdpi
