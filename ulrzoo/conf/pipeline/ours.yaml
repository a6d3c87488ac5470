# @package _global_
# Ours (the paper's method): FJL with the feature loss from the agglomerative feature extractor (AFE)
# and the adversarial loss from the segmentation-aware discriminator (SAD).
#   w/o SAD: disc=rgb     w/o AFE: afe=vgg     both removed: fjl
defaults:
  - override /disc: sad
  - override /afe: agglomerative
pipeline:
  name: ours
  is_stage: false
  input: lr
  sr_from: stage
  seg_from: stage
  train: [sr, seg]
  alpha: 0.3
  weights: {l2: 0.5, fea: 0.01, adv: 0.01, boundary: 0.0}   # boundary: not in the paper (off)
  max_epochs: ${scale.epochs.joint}
  monitor: val/mIoU
