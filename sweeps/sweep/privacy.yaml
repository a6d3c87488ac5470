# @package _global_
# The privacy half of the paper (Tables 1, 7, 8, 10; report tables table1, table7, table8, table10,
# privacy_attack): the resolution runs Ours-8 / Ours (16) / Ours-32 as jobs, then -- after the jobs, as
# subprocesses of the sweeper -- the reconstruction attacker at 8/16/32 and one privacy evaluation of all of
# them into <sweep dir>/privacy. Report: python -m ulrzoo.report <sweep dir>.
defaults:
  - /zoo_sweep
  - _self_

sweep:
  name: privacy

hydra:
  sweeper:
    entries: [ours-8, ours, ours-32]
    privacy:
      data: privacy_synthetic          # or privacy_folder, with eval_args: [data.root=DIR]
      evaluator: ocr,face,face_id      # add vlm with eval_args: [evaluator.vlm.base_url=..., evaluator.vlm.model=...]
      eval_args: []
      attack_lr_sizes: [8, 16, 32]
      attack_data: privacy_synthetic
      attack_args: []                  # e.g. [scale=paper, device=cuda]
