# @package _global_
# Stage: ESRGAN-style pretraining of the SR network (pixel L1, VGG perceptual, vanilla GAN with an RGB discriminator).
# Deviates from ESRGAN (docs/FIDELITY.md): ONE phase from random init with ESRGAN's GAN-phase weights from the first
# step (ESRGAN: an L1-only PSNR phase first, then the GAN phase from it), non-relativistic BCE (ESRGAN: relativistic
# average), and ulrzoo's spectral-norm PatchGAN (conf/disc/rgb.yaml; ESRGAN: a VGG-style discriminator with BatchNorm).
# An L1-only phase: pipeline.weights.l1=1.0 pipeline.weights.percep=0 pipeline.weights.adv=0 (zero drops a term).
defaults:
  - override /disc: rgb
  - override /afe: vgg
pipeline:
  name: sr_pretrain
  is_stage: true
  input: lr
  sr_from: init
  seg_from: none
  train: [sr]
  alpha: 0.0
  weights: {l1: 0.01, percep: 1.0, adv: 0.005}   # ESRGAN's GAN-phase weights, from step 0 here
  max_epochs: ${scale.epochs.sr_pretrain}
  monitor: val/psnr
  key_ignore: [data.depth]   # SR pretraining never sees the depth frame
  key_parts: [pipeline, data, degrade, sr, disc, afe, optim, seed, scale.batch_size, scale.limit_train_batches, trainer.precision]
