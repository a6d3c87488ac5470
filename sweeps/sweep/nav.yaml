# @package _global_
# Table 9: the four methods of the paper's navigation experiment trained on data=simworld (quick scale by
# default; the stages are shared), then -- after the jobs, as a subprocess of the sweeper -- the 40-trial
# protocol of each and of the ground-truth oracle into <sweep dir>/nav.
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
    nav:
      oracle: true
      eval_args: []          # e.g. [device=cuda] or protocol.repeats=1
