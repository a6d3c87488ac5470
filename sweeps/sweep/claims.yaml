# @package _global_
# The claims the seeds decide (issue #27): Ours against FJL (Deep) and against its two ablations, at as many seeds
# as a paired one-sided t-test needs to detect a 1-point mIoU difference with 80% power, at most 10
# (ulrzoo.report.claims.seeds_needed, from the per-pair spread of the 3-seed sweep; baselines/quick-synthetic/claims).
#   python -m ulrzoo -m +sweep=claims
#   python -m ulrzoo.report <sweep dir>
# One seed at a time (entries are the outer loop of a sweep): python -m ulrzoo -m +sweep=claims seed=3
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: claims

hydra:
  sweeper:
    entries: [ours, fjl-deep, ours-wo-sad, ours-wo-afe]
    params:
      seed: 0,1,2,3,4,5,6,7,8,9
