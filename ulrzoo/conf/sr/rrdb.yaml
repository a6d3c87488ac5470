# ESRGAN RRDB generator, the authors' topology (23 blocks / 64 features / growth 32 at paper scale).
_target_: ulrzoo.models.sr.RRDBNet
num_block: ${scale.rrdb.num_block}
num_feat: ${scale.rrdb.num_feat}
growth: ${scale.rrdb.growth}
bicubic_skip: ${scale.sr_bicubic_skip}   # quick / medium: learn a residual over bicubic (not in the paper)
scale: ${ulrzoo_div:${scale.hr},${scale.sr_in}}   # upscales from the SR input size to HR
in_size: ${scale.sr_in}                           # the LR image is bicubic-upsampled to this first
