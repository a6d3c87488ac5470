# Segmentation-aware discriminator (the paper's SAD): concat(image, segmentation), 3 + C channels.
# real = (HR image, one-hot GT), fake = (SR image, softmax prediction). Spectral norm on every layer, BCE.
_target_: ulrzoo.models.disc.Discriminator
num_classes: ${num_classes}
base_channels: 64
num_layers: 4
