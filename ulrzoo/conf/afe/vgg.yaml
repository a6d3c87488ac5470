# VGG perceptual features (ESRGAN): VGG19 conv5_4 before ReLU at paper scale; the quick scale uses vgg11 conv4_2.
_target_: ulrzoo.models.afe.VGGFeatures
arch: ${scale.vgg.arch}
layer: ${scale.vgg.layer}
weights: ${ulrzoo_weight:${scale.vgg.arch}}   # torchvision vgg19-dcbb9e9d.pth / vgg11-8a719046.pth
allow_random: ${weights.allow_random}
