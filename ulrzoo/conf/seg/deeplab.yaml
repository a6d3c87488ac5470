# DeepLabV3+ (the authors' architecture): ResNet encoder at output stride 16 with multi-grid, ASPP, 48-ch decoder.
name: deeplab
rgb_only: true
_target_: ulrzoo.models.deeplab.DeepLabV3Plus
num_classes: ${num_classes}
encoder_depth: ${scale.resnet_depth}   # ResNet-101 at paper scale, ResNet-18 at quick scale
output_stride: 16
multi_grid: [1, 2, 4]
input_norm: imagenet
encoder_weights: ${ulrzoo_weight:resnet${scale.resnet_depth}}   # torchvision ResNet ImageNet .pth (ulrzoo.weights)
allow_random: ${weights.allow_random}
