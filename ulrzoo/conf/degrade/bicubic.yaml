# Antialiased bicubic (matches PIL's Image.resize BICUBIC), then 8-bit quantization: what the paper simulates.
_target_: ulrzoo.data.degrade.Degradation
lr_size: 16
method: bicubic
quantize: true
