# `ulrzoo attack train` (ulrzoo/cli/attack.py, ulrzoo.privacy.attacker): the reconstruction attacker's settings,
# composed with Hydra from this folder; scale=quick|paper (scale/<name>.yaml) sets arch, hr, sr_in, steps and num.
defaults:
  - _self_
  - scale: quick

data: privacy_synthetic   # the built-in set's train split (the only set the attacker trains on)
lr_size: 16               # the input side it attacks
batch: 8
crop: 144                 # HR crop side (rounded down to a multiple of hr / lr_size)
near_region: 0.75         # share of crops taken around a private region (text or face box)
face_share: 0.5           # share of each batch drawn among the face images (a third of the set, and few of its
                          # private pixels: a uniform draw trains mostly on text)
lr: 5.0e-4                # Adam, cosine-annealed to 0 over the steps
l1: 0.2                   # loss weights: pixel L1 over the crop ...
region: 1.0               # ... L1 inside the ground-truth boxes of text and faces ...
edge: 1.0                 # ... L1 of the image gradients inside those boxes ...
face_weight: 2.0          # ... where a face box weighs this much against a text box's 1 ...
percep: 0.0               # ... and the VGG perceptual term: only with the pretrained VGG present (a random VGG is no loss)
seed: 0
device: cpu               # cpu | cuda | auto
out: null                 # default <paths.output_dir>/privacy/attack-lr<lr_size>-<scale>, e.g. outputs/privacy/attack-lr16-quick
paths:
  output_dir: ${oc.env:ULRZOO_OUTPUT,outputs}   # as a run's (conf/paths/default.yaml): where out= defaults to
