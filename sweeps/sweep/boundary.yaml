# @package _global_
# Not in the paper: the boundary-aware term against Ours in the same seeds, with DeepLab and DFormer
# (the report's `claims` table tests it on BF and mIoU, paired by seed).
#   python -m ulrzoo -m +sweep=boundary seed=0,1,2
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: boundary

hydra:
  sweeper:
    entries: [ours, ours-boundary, ours-df, ours-boundary-df]
