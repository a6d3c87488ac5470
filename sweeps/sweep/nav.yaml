# @package _global_
# Table 9: the four methods of the paper's navigation experiment trained on data=simworld with the nav recipe
# (scale=nav: quick's networks, 10 joint epochs; the stages are shared), then -- after the jobs, as a subprocess
# of the sweeper -- the 40 trials in 5 houses of each and of the ground-truth oracle into <sweep dir>/nav.
#   python -m ulrzoo -m +sweep=nav
#   python -m ulrzoo.report <sweep dir>/nav
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: nav

hydra:
  sweeper:
    entries: [fjl-deep, mmtseg-df, ours, pp384-sam]
    params:
      data: simworld         # every job trains where it is tested
      scale: nav             # the Table 9 recipe (ulrzoo/conf/scale/nav.yaml)
    nav:
      oracle: true
      eval_args: [model.backend=onnx, protocol.houses=5]   # the committed table; e.g. protocol.houses=1 for a quick look
