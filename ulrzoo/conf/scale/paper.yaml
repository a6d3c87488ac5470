# Every setting of the paper (its Sec. 4, implementation details). Where ulrzoo still departs from the paper or its components
# at this scale -- one-phase ESRGAN pretraining with ulrzoo's PatchGAN, zero-initialized SAM adapters, the DFormer
# variant, the SAM head -- see docs/FIDELITY.md.
name: paper
allow_random_weights: false   # every pretrained file must be there (ulrzoo weights scale=paper ...)
hr: 384
sr_in: 96           # the authors feed the generator the 16x16 image bicubic-upsampled to 96x96
native_sr_out: 128  # sr=rrdb_native (not in the paper): the generator's output from the 16x16 frame (x8);
                    # the segmenter runs at this size, its logits upsampled to hr. lr_size * 2^k, at most hr
batch_size: 16
lr: 1.0e-4          # optim.lr
epochs: {hr_seg: 100, sr_pretrain: 100, joint: 100}   # sr_pretrain: one phase (ESRGAN runs an L1 phase first)
limit_train_batches: null
limit_val_batches: null
rrdb: {num_block: 23, num_feat: 64, growth: 32}
sr_bicubic_skip: false   # ESRGAN's generator as the authors released it
resnet_depth: 101
vit: {variant: vit_b, embed_dim: null, depth: null, num_heads: null, global_attn_indexes: null, window_size: 14,
      patch_size: 16,
      pretrained: "sam_${.variant}"}   # weights key of the official checkpoint
dformer: {variant: large, depths: null, pretrained: "dformer_${.variant}"}   # the paper does not name the variant; see conf/seg/dformer.yaml
vgg: {arch: vgg19, layer: conv5_4}   # ESRGAN's perceptual layer
agglomerative:      # RADIOv2.5-g, loaded from a local clone + checkpoint (nothing downloads)
  _target_: ulrzoo.models.afe.RadioFeatures
  repo_dir: ${ulrzoo_weight:radio_repo}
  checkpoint: ${ulrzoo_weight:${.version}}
  version: radio_v2.5-g
  allow_random: ${weights.allow_random}
