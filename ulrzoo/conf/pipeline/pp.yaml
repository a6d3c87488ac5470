# @package _global_
# PP: the 16x16 image bicubic-upsampled to HR, segmented by the HR-trained segmenter. Test only.
defaults:
  - override /disc: null
  - override /afe: null
pipeline:
  name: pp
  is_stage: false
  input: lr
  sr_from: bicubic
  seg_from: stage
  train: []
  alpha: 1.0
  weights: {}
  max_epochs: 0
  monitor: val/mIoU
