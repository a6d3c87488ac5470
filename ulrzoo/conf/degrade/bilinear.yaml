# Antialiased bilinear (PIL-like), then 8-bit quantization.
_target_: ulrzoo.data.degrade.Degradation
lr_size: 16
method: bilinear
quantize: true
