# @package _global_
# The input-resolution trade-off (the paper's Table 8; report table `table8`): the method from 8x8, 16x16 (`ours`)
# and 32x32 inputs, and SAM on 384x384.
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: resolution

hydra:
  sweeper:
    entries: [ours-8, ours, ours-32, pp384-sam]
