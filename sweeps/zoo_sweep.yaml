# @package _global_
# What every zoo sweep shares (each sweeps/sweep/<name>.yaml includes it and sets sweep.name and the entries):
#   the zoo sweeper, the folders  <paths.output_dir>/sweeps/<sweep>/<date>/<entry>-<scale>-seed<seed>[/<extra>]
#   (<extra>: the job's overrides beyond its entry's, e.g. optim.lr=0.001), and the wandb group (the sweep's
#   name) and run name (the job's folder name).
defaults:
  - override /hydra/sweeper: zoo

logger:
  wandb:
    group: ${sweep.name}
    name: ${hydra:sweep.subdir}

hydra:
  sweep:
    dir: ${paths.output_dir}/sweeps/${sweep.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${zoo}-${scale.name}-seed${seed}${ulrzoo_tag:${ulrzoo_zoo_extra:${zoo},${hydra:overrides.task}}}
