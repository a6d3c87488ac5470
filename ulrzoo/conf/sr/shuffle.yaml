# Not in the paper: the quick privacy attacker's generator (ulrzoo.models.sr.ShuffleSR). It runs on the LR frame
# itself (no bicubic copy first) and pixel-shuffles up by scale.hr / degrade.lr_size (e.g. 16 -> 384, x24).
name: shuffle       # marks the generator for the size checks (config.validation.validate)
_target_: ulrzoo.models.sr.ShuffleSR
num_feat: 64
num_block: 8
min_feat: 16
bicubic_skip: true
scale: ${ulrzoo_div:${scale.hr},${degrade.lr_size}}
in_size: ${degrade.lr_size}
