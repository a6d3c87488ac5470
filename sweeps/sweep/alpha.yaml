# @package _global_
# The alpha ablation (the paper's Table 11; report table `table11`): the weight of the segmentation loss,
# 0.1 / 0.3 (`ours`) / 0.5 / 0.7.
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: alpha

hydra:
  sweeper:
    entries: [ours-alpha0.1, ours, ours-alpha0.5, ours-alpha0.7]
