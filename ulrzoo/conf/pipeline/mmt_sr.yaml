# @package _global_
# MMT-SR: train the SR network with CE through the frozen HR-trained segmenter (optional SR terms via weights).
defaults:
  - override /disc: null
  - override /afe: null
pipeline:
  name: mmt_sr
  is_stage: false
  input: lr
  sr_from: stage
  seg_from: stage
  train: [sr]
  alpha: 1.0
  weights: {}
  max_epochs: ${scale.epochs.joint}
  monitor: val/mIoU
