# @package _global_
# Ours distilled into another generator (not in the paper; issue #27): the `ours` recipe plus a knowledge-
# distillation term on the segmentation side, the KL divergence from the trained paper-shaped Ours' HR logits
# (the ours_teacher stage, trained once per data/scale/seed and reused) to the student's, at kd_temperature.
# The zoo's `ours-distilled` is the native-16x16 student (sr=rrdb_native): ~19x fewer FLOPs than Ours at the
# paper scale. L = (1-a) (l2 L_2 + fea L_fea + adv L_adv) + a (L_ce + kd L_kd).
#   no distillation: pipeline.weights.kd=0 (the student is then `ours` with its generator)
defaults:
  - ours
  - _self_

pipeline:
  name: ours_distilled
  teacher_from: ours_teacher
  kd_temperature: 2.0    # ours: a common choice for dense distillation, not tuned here
  weights: {kd: 1.0}     # added to ours' l2 / fea / adv (weight beside CE, both times alpha)
