# DFormer RGB-D encoder (own implementation, official parameter names) + Ham head (NMF, runs on CPU and GPU).
# The paper does not name its DFormer variant: the paper scale uses Large, the most common SUN RGB-D
# setting (and the paper's 0.22 s per image suggests a large model); the quick scale a Tiny with fewer blocks.
name: dformer
rgb_only: false                        # takes a depth stream: with data.depth=true the ULR depth frame
_target_: ulrzoo.models.dformer.DFormerSeg
num_classes: ${num_classes}
variant: ${scale.dformer.variant}
depths: ${scale.dformer.depths}
head: ham                              # ham | mlp
depth_source: ${ulrzoo_if:${data.depth},depth,rgb}   # rgb (official RGB-only: RGB stands in for depth) | zeros | depth
checkpoint: ${ulrzoo_weight:${scale.dformer.pretrained}}   # DFormer_<Variant>.pth.tar; null key = random by design
allow_random: ${weights.allow_random}
drop_path_rate: 0.1
