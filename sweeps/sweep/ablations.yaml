# @package _global_
# The method's ablations (Table 3's last rows): the full method, without the SAD discriminator (an RGB one),
# without the AFE extractor (VGG features).
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: ablations

hydra:
  sweeper:
    entries: [ours, ours-wo-sad, ours-wo-afe]
