# Quick's networks and schedule at HR 128. Why it exists: at quick scale sr_in (16) equals the 16x16 LR frame,
# so the paper-shaped generator (sr=rrdb, input bicubic-upsampled to sr_in) and the native one (sr=rrdb_native,
# the frame itself) are the same network there. Here the paper-shaped one runs on a 32x32 bicubic copy and
# outputs 128 (x4), the native one outputs 64 from the 16x16 frame (x4) -- the paper's 96 -> 384 vs 16 -> 128
# at a size this CPU can train.
defaults:
  - quick     # every other value: the quick scale's (networks, batch, epochs, weights policy)
  - _self_

name: medium
hr: 128             # HR image / output segmentation size
sr_in: 32           # SR network input (the 16x16 LR image bicubic-upsampled to this size)
vit: {patch_size: 16}   # the same 8x8 token grid as quick's on the 128 image
native_sr_out: 64   # sr=rrdb_native: the generator's output from the 16x16 frame (x4); the segmenter runs at
                    # this size, its logits upsampled to hr. lr_size * 2^k, at most hr
