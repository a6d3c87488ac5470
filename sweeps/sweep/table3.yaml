# @package _global_
# Table 3: every method x backbone of the paper's main table (21 rows), SUN RGB-D test; its runs also fill the
# report's table4 (image and region metrics) and table5 (MPICD), the paper's Tables 4 and 5.
#   python -m ulrzoo -m +sweep=table3                              (quick scale, CPU)
#   python -m ulrzoo -m +sweep=table3 scale=paper trainer=gpu      (the paper's setting, one GPU)
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: table3

hydra:
  sweeper:
    entries: [pp384-sam, pp384-df, pp384-deep,
              pp-sam, pp-df, pp-deep,
              srpp-sam, srpp-df, srpp-deep,
              mmtsr-sam, mmtsr-df, mmtsr-deep,
              mmtseg-sam, mmtseg-df, mmtseg-deep,
              fjl-sam, fjl-df, fjl-deep,
              ours-wo-sad, ours-wo-afe, ours]
