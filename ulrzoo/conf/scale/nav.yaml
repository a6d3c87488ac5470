# The Table 9 recipe (data=simworld): quick's networks, sizes and stages, with the joint stage trained longer.
# At quick's 2 joint epochs (80 steps) Ours reached floor .909 and a target mean of .479 on simworld's test
# split, at 10 epochs .930 and .538 (docs/NAV.md). The stages (sr_pretrain, hr_seg) keep quick's settings, so
# their cached results are shared with quick's runs.
#   python -m ulrzoo +pipeline=ours +seg=deeplab data=simworld scale=nav
defaults:
  - quick
  - _self_

name: nav
epochs: {hr_seg: {default: 40, sam: 80}, sr_pretrain: 1, joint: 10}
