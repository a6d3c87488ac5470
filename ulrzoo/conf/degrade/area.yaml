# Pixel binning: each LR pixel averages its HR block, as a native low-resolution sensor integrates light.
_target_: ulrzoo.data.degrade.Degradation
lr_size: 16
method: area
quantize: true
