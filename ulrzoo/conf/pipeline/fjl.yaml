# @package _global_
# FJL: fully joint learning of SR + segmentation.
#   L = (1-a)(l1 L2 + l2 L_fea[VGG] + l3 L_adv[RGB disc]) + a CE, with l1=0.5, l2=0.01, l3=0.01, a=0.3.
# The SR starts from sr_pretrain and the segmenter from hr_seg (pipeline.seg_from=init starts it from ImageNet).
defaults:
  - override /disc: rgb
  - override /afe: vgg
pipeline:
  name: fjl
  is_stage: false
  input: lr
  sr_from: stage
  seg_from: stage
  train: [sr, seg]
  alpha: 0.3
  weights: {l2: 0.5, fea: 0.01, adv: 0.01, boundary: 0.0}   # boundary: not in the paper (off)
  max_epochs: ${scale.epochs.joint}
  monitor: val/mIoU
