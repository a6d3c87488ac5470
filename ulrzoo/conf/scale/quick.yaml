# CPU-sized: every code path of the paper scale, with smaller sizes and shorter training.
name: quick
allow_random_weights: true    # a missing pretrained file: random init and one warning per run
hr: 64              # HR image / output segmentation size
sr_in: 16           # SR network input (the 16x16 LR image bicubic-upsampled to this size)
native_sr_out: 32   # sr=rrdb_native: the generator's output from the 16x16 frame (x2); the segmenter runs
                    # at this size, its logits upsampled to hr. lr_size * 2^k, at most hr
batch_size: 8
# The quick recipe departs from the paper's optimiser settings (paper.yaml keeps them exact) because a few CPU
# minutes of training from random weights are not the paper's 100 epochs from pretrained ones: with the paper's
# lr, 16x16 ViT patches and a plain RRDB the main command learned only floor, wall and ceiling. What each key
# below bought, and the seed spread: docs/FIDELITY.md, "The quick recipe".
lr: 1.0e-3          # optim.lr: from random init, 1e-4 barely moves in 400 steps
# Most of the budget goes to the cheap HR segmenter the runs start from. The adapter ViT from random init needs
# twice the CNNs' epochs before sofa and table reach .10 IoU at every seed; scale.epochs.hr_seg=N sets N for all.
epochs: {hr_seg: {default: 40, sam: 80}, sr_pretrain: 1, joint: 2}
limit_train_batches: 40     # batches per epoch (null = the whole train split)
limit_val_batches: null
rrdb: {num_block: 2, num_feat: 32, growth: 16}
sr_bicubic_skip: true   # the generator learns a residual over bicubic: one SR epoch cannot learn the identity
resnet_depth: 18
vit: {variant: vit_b, embed_dim: 96, depth: 2, num_heads: 2, global_attn_indexes: [1], window_size: 4,
      patch_size: 8,      # an 8x8 token grid on the 64 image (the paper: 24x24 on 384); 16 left 4x4 tokens
      pretrained: null}   # custom-size ViT: no published checkpoint fits, random init by design
dformer: {variant: tiny, depths: [1, 1, 2, 1], pretrained: null}   # custom depths: random init by design
vgg: {arch: vgg11, layer: conv4_2}
# The feature extractor of `ours` (AFE). No foundation model can be loaded offline at this scale, and a random
# timm network's features are noise, so it is the hr_seg stage's frozen segmenter (afe=hr_seg, not in the
# paper), which the cache holds and which carries real semantics. afe=timm gives the random resnet10t.
agglomerative:
  _target_: ulrzoo.models.afe.SegmenterFeatures
  from_stage: hr_seg
