# @package _global_
# Can the native-16x16 model keep Ours' accuracy (issue #27)? Ours (paper-shaped), the native model trained as
# Ours is, and the native model distilled from Ours (the ours_teacher stage: Ours itself, trained once per seed in
# the stage cache), at the medium scale, where the two generators differ (32 -> 128 against 16 -> 64), 3 seeds.
# The result, and which of these jobs it ran: baselines/medium-synthetic/distill/README.md.
#   python -m ulrzoo -m +sweep=distill                         # the scale's 2 joint epochs
#   python -m ulrzoo -m +sweep=distill pipeline.max_epochs=8   # the students at 8 (a quarter of the FLOPs a step)
#   python -m ulrzoo.report <sweep dir>
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: distill

hydra:
  sweeper:
    entries: [ours, ours-native, ours-distilled]
    params:
      scale: medium
      seed: 0,1,2
