# @package _global_
# MMT-Seg: train the HR-initialised segmenter on the frozen pretrained SR network's outputs (CE).
defaults:
  - override /disc: null
  - override /afe: null
pipeline:
  name: mmt_seg
  is_stage: false
  input: lr
  sr_from: stage
  seg_from: stage
  train: [seg]
  alpha: 1.0
  weights: {}
  max_epochs: ${scale.epochs.joint}
  monitor: val/mIoU
