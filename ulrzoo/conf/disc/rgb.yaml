# RGB discriminator (ESRGAN pretraining, FJL): sees the image only. Spectral norm on every layer, BCE.
_target_: ulrzoo.models.disc.Discriminator
num_classes: 0
base_channels: 64
num_layers: 4
