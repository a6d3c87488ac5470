# @package _global_
# SR+PP: the ESRGAN-pretrained SR network, then the HR-trained segmenter. Test only.
defaults:
  - override /disc: null
  - override /afe: null
pipeline:
  name: sr_pp
  is_stage: false
  input: lr
  sr_from: stage
  seg_from: stage
  train: []
  alpha: 1.0
  weights: {}
  max_epochs: 0
  monitor: val/mIoU
