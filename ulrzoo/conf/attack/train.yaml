# `ulrzoo attack train` (ulrzoo/cli/attack.py, ulrzoo.privacy.attacker): the reconstruction attacker's settings,
# composed with Hydra from this folder; scale=quick|paper (scale/<name>.yaml) sets hr, sr_in, steps and num.
defaults:
  - _self_
  - scale: quick

data: privacy_synthetic   # the built-in set's train split (the only set the attacker trains on)
lr_size: 16               # the input side it attacks
batch: 8
crop: 64                  # HR crop side
lr: 2.0e-4
l1: 1.0                   # loss weights: pixel L1 ...
percep: 0.05              # ... and the VGG perceptual term (0: none)
seed: 0
device: cpu               # cpu | cuda | auto
out: null                 # default <paths.output_dir>/privacy/attack-lr<lr_size>-<scale>, e.g. outputs/privacy/attack-lr16-quick
paths:
  output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}   # as a run's (conf/paths/default.yaml): where out= defaults to
