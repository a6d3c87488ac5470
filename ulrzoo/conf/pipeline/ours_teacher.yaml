# @package _global_
# Stage (not in the paper): the paper-shaped Ours trained as the teacher of pipeline=ours_distilled. It is the
# `ours` recipe with the paper's generator (sr=rrdb: the bicubic copy of the frame in, HR out), whatever the
# student's generator is (not_inherited: the run's sr overrides stay with the student). Its own stages
# (sr_pretrain, hr_seg) come from the cache as for any run; its results.json has the teacher's test scores.
defaults:
  - ours
  - override /sr: rrdb
  - _self_

pipeline:
  name: ours_teacher
  is_stage: true
  not_inherited: [sr]
  key_parts: [pipeline, data, degrade, sr, seg, disc, afe, optim, seed, num_classes, ignore_index, count_background,
              scale, trainer.precision]
