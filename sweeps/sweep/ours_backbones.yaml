# @package _global_
# Not in the paper: the method with each segmentation backbone (DeepLabV3+, DFormer, SAM); report table `ours`.
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: ours_backbones

hydra:
  sweeper:
    entries: [ours, ours-df, ours-sam]
