# One GPU; trainer.devices=N runs DDP; trainer.precision=bf16-mixed or 16-mixed for mixed precision.
defaults:
  - cpu
  - _self_
accelerator: gpu
devices: 1
precision: 32-true
