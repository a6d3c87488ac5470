# @package _global_
# Stage: the segmenter trained on HR images (the "384 PP" row and the init of the LR pipelines).
defaults:
  - override /disc: null
  - override /afe: null
pipeline:
  name: hr_seg
  is_stage: true
  input: hr                 # trains and tests on the HR image itself
  sr_from: identity         # identity | bicubic | init | stage
  seg_from: init            # none | init | stage
  train: [seg]
  alpha: 1.0                # L = (1-a) * SR terms + a * CE
  weights: {}
  max_epochs: ${ulrzoo_for_seg:${scale.epochs.hr_seg},${seg.name}}   # an integer, or {default: N, <seg>: M}
  monitor: val/mIoU
  key_ignore: [data.degradation]   # the HR segmenter never sees the LR image
  key_parts: [pipeline, data, seg, optim, seed, num_classes, ignore_index, count_background, scale.batch_size, scale.limit_train_batches, trainer.precision]
