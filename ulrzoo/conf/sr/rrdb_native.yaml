# Not in the paper (zoo entry ours-native): the same RRDB generator run on the native 16x16 ULR frame rather
# than on its 96x96 bicubic copy, upsampling x8 to scale.native_sr_out (paper 128, medium 64, quick 32).
# The segmenter runs on that smaller SR image; ULRModel upsamples its logits to scale.hr (bilinear).
# Training compares the SR image with the HR image resized to its size (docs/PERFORMANCE.md).
name: rrdb_native   # marks the native generator for the size checks (ulrzoo.models.native_size)
_target_: ulrzoo.models.sr.RRDBNet
num_block: ${scale.rrdb.num_block}
num_feat: ${scale.rrdb.num_feat}
growth: ${scale.rrdb.growth}
bicubic_skip: ${scale.sr_bicubic_skip}   # quick / medium: learn a residual over bicubic (not in the paper)
scale: ${ulrzoo_div:${scale.native_sr_out},${degrade.lr_size}}   # native frame -> native_sr_out (a power of two)
in_size: ${degrade.lr_size}                                       # no bicubic copy: the frame as the camera gives it
